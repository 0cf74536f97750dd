"""`jaxcal.runtime.signals.import_pycolmap` keeps the process's fatal-signal handlers: a
plain `import pycolmap` replaces them with glog's failure handler (which can deadlock, see
docs/guides/reliability.md), the helper leaves them as they were. Each case runs in a fresh
interpreter, where pycolmap is not loaded yet; the reference is the kernel's own record of
which signals the process catches (/proc/self/status SigCgt)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = """
import json, signal, sys
sys.path.insert(0, {root!r})
def caught():
    for line in open("/proc/self/status"):
        if line.startswith("SigCgt:"):
            mask = int(line.split()[1], 16)
    return sorted(s for s in (signal.SIGSEGV, signal.SIGABRT, signal.SIGBUS, signal.SIGILL,
                              signal.SIGFPE, signal.SIGTERM) if mask >> (int(s) - 1) & 1)
before = caught()
{do}
print(json.dumps({{"before": before, "after": caught()}}))
"""


def _probe(do: str) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE.format(root=str(ROOT), do=do)],
                         capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


pytestmark = pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs /proc")


def test_a_plain_pycolmap_import_takes_the_fatal_signals():
    r = _probe("import pycolmap")
    assert r["before"] == []
    assert set(r["after"]) >= {11, 6, 7}  # SIGSEGV, SIGABRT, SIGBUS: glog's handler


def test_import_pycolmap_leaves_the_handlers_as_they_were():
    r = _probe("from jaxcal.runtime.signals import import_pycolmap; import_pycolmap()")
    assert r["after"] == r["before"] == []
    # with faulthandler on (as pytest has it): its signals stay caught and nothing is added;
    # glog's would add SIGTERM, which faulthandler leaves alone
    alone = _probe("import faulthandler; faulthandler.enable()")["after"]
    r = _probe("import faulthandler; faulthandler.enable()\n"
               "from jaxcal.runtime.signals import import_pycolmap; import_pycolmap()")
    assert alone and 15 not in alone
    assert r["after"] == alone
    plain = _probe("import faulthandler; faulthandler.enable()\nimport pycolmap")
    assert 15 in plain["after"]  # the reference: the plain import does take SIGTERM
