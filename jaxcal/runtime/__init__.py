"""Process-level plumbing behind the solver: nothing here is mathematics.

x64 (the float64 guard, synchronous CPU dispatch, the persistent compilation cache), device
(CPU / GPU selection), compile (XLA compile options of the solver's executables), blas
(OpenBLAS threads around XLA's solves), memory (returning the allocator's freed heap),
executables (the in-process cache of compiled solves), stored (compiled phase sets on
disk) and threads (what a process's threads wait on, for hang reports).
`jaxcal.ba.execution` is the one solver module that uses them.
"""
