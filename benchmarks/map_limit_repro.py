"""The minimal reproducer of the in-process compile failure: one process that keeps every
XLA:CPU executable it compiles, until it reaches the kernel's limit on memory maps.

Run:  python benchmarks/map_limit_repro.py      (in its own process: it ends by crashing)

Each executable jaxlib loads holds memory maps of its own (its code and data sections). This
script compiles tiny programs of distinct shapes, keeps them all, and prints the process's
map count (/proc/self/maps) against vm.max_map_count as it goes. When the count reaches the
limit, LLVM's JIT cannot map the next program ("LLVM compilation error: Cannot allocate
memory" on stderr) and the process dies of a segmentation fault inside the compile, with no
Python exception. This is what ended (and, with glog's signal handler installed, hung) the
test suite in one pytest process: every distinct problem structure adds compiled solvers that
jaxcal's compile cache used to keep for the process (docs/guides/reliability.md). Not run by
`python -m benchmarks` (no `main`): it takes minutes and crashes by design.
"""

import time

import jax
import jax.numpy as jnp


def _maps() -> int:
    with open("/proc/self/maps", "rb") as f:
        return sum(1 for _ in f)


def run(report_every: int = 250) -> None:
    jax.config.update("jax_enable_x64", True)
    with open("/proc/sys/vm/max_map_count") as f:
        limit = int(f.read())
    keep, t0, k = [], time.time(), 0
    print(f"limit {limit}, start {_maps()} maps", flush=True)
    while True:
        k += 1
        f = jax.jit(lambda x, k=k: jnp.cumsum(x) * k)
        try:
            keep.append(f.lower(jnp.ones(k + 2)).compile())
        except Exception as e:  # not reached with jaxlib 0.10: the process faults first
            print(f"compile {k} raised {type(e).__name__}: {str(e)[:300]} at {_maps()} maps",
                  flush=True)
            return
        if k % report_every == 0:
            print(f"{k} executables, {_maps()} maps, {time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    run()
