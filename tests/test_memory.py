"""torchtrack.memory: freed memory kept mapped (a large buffer allocated again is not faulted in
again), malloc's defaults otherwise, and the TORCHTRACK_KEEP_MEMORY switch. The page faults are
counted in fresh processes, whose heaps no earlier test has shaped."""
import json
import subprocess
import sys

import pytest

from torchtrack import memory

PROBE = """
import json, resource, sys, torch
from torchtrack import memory
kept = memory.keep_freed_memory(sys.argv[1] == "on") and sys.argv[1] == "on"
out = []
for _ in range(16):
    a = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t = torch.empty(16 * 2**20)                   # 64 MiB: above malloc's largest mmap threshold (32 MiB)
    t.fill_(1.0)
    del t
    out.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - a)
print(json.dumps({"kept": kept, "faults": out, "pages": 16 * 2**20 * 4 // resource.getpagesize()}))
"""


def _probe(setting):
    r = subprocess.run([sys.executable, "-c", PROBE, setting], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_kept_memory_is_not_faulted_in_again():
    if memory._glibc() is None:
        pytest.skip("not Linux with glibc: keep_freed_memory does nothing here")
    default, kept = _probe("off"), _probe("on")
    pages = default["pages"]
    assert not default["kept"] and kept["kept"]
    assert min(default["faults"]) > pages // 2               # every allocation faults its pages in
    # kept: after the first few (the heap settles: the first one to five allocations fault in runs),
    # reused as they are
    faulted = [f > pages // 2 for f in kept["faults"]]
    assert sum(faulted[8:]) <= 1 and sum(faulted) <= 8


def test_switches_and_environment(monkeypatch):
    was = memory.memory_kept()
    try:
        monkeypatch.setenv("TORCHTRACK_KEEP_MEMORY", "0")
        memory.keep_freed_memory(False)
        assert memory.keep_freed_memory_from_env() is False and not memory.memory_kept()
        monkeypatch.setenv("TORCHTRACK_KEEP_MEMORY", "1")
        glibc = memory._glibc() is not None
        assert memory.keep_freed_memory_from_env() == glibc and memory.memory_kept() == glibc
        assert memory.keep_freed_memory(False) == glibc and not memory.memory_kept()
    finally:
        memory.keep_freed_memory(was)
