"""How a compiled solve is executed: the one place where the solver meets the runtime.

The mathematics (`lm`, `normal`, `linear`, `covariance`) is pure and jit-able; this package
decides how it runs, from `SolveOptions.execution`:

* "fused": the whole optimistix loop as one executable (`fused`); what `Core` jits and vmaps.
* "stepped": the loop driven from the host with one executable per phase of a step
  (`stepped`), so each compile holds fewer kernels: a lower compile-time peak memory.
* "sharded": the fused loop with observations and points split over `SolveOptions.devices`
  devices (`sharded`).
* "auto": "sharded" on several devices, else "stepped".

Each path reaches the same iterates (tests compare them). The compile caches, BLAS thread
limits and heap trimming come from `jaxcal.runtime`.
"""

from __future__ import annotations

from ..config import EXECUTIONS as EXECUTIONS, SolveOptions

# the dense paths hold S, its factor and the solve's temporaries: about this many n_c x n_c
# float64 matrices at once
DENSE_COPIES = 3


def resolve(options: SolveOptions) -> str:
    """The execution `options` asks for, "auto" resolved ("sharded" on several devices,
    else "stepped"). ValueError where the choice and `devices` disagree."""
    ex, n = options.execution, options.devices
    if ex == "auto":
        return "sharded" if n > 1 else "stepped"
    if ex == "sharded" and n < 2:
        raise ValueError("SolveOptions(execution='sharded') needs devices >= 2; with one device "
                         "use execution='fused' or 'stepped'.")
    if ex != "sharded" and n > 1:
        raise ValueError(f"SolveOptions(execution={ex!r}) runs on one device but devices={n}; "
                         "use execution='sharded' (or 'auto') to split the solve over devices.")
    return ex


def check_memory(st, covariance: bool) -> None:
    """ValueError before anything is compiled where the chosen linear solver's dense matrices
    (and a dense covariance) would not fit the memory available now, with the estimate and
    the path that fits."""
    from ...runtime.memory import available_bytes

    dense = st.linear_solver == "dense_cholesky" or covariance
    need = DENSE_COPIES * 8.0 * st.n_c ** 2 if dense and st.n_c else 0.0
    have = available_bytes()
    if have is None or need <= have:
        return
    what = ("SolveOptions(linear_solver='dense_cholesky')" if st.linear_solver == "dense_cholesky"
            else "the dense posterior covariance")
    fix = ("use linear_solver='sparse_cholesky' (its memory grows with the factor's fill, "
           "not n_c^2)" if st.linear_solver == "dense_cholesky" else "solve with covariance=False")
    raise ValueError(f"{what} needs about {need / 2**30:.1f} GiB for {st.n_c} camera-side "
                     f"unknowns, more than the {have / 2**30:.1f} GiB available; {fix}.")


def run(what: str, st, options: SolveOptions, *args):
    """Run the solve ("solve": args (data,)) or the covariance ("covariance": args (y, data,
    cost)) under `options`' execution, compiling once per (structure, options, input shapes);
    returns (out dict, compile_s, run_s). The covariance is always one executable."""
    from . import fused

    if what == "solve" and resolve(options) == "stepped":
        from .stepped import run_stepped

        return run_stepped(st, options, *args)
    return fused.run(what, st, options, *args)


def num_compiled() -> int:
    """How many solvers have been compiled in this process (one per problem structure and
    SolveOptions; every fix pattern of a structure shares it)."""
    from ...runtime.executables import built_keys

    return len(built_keys(("stepped", "solve")))
