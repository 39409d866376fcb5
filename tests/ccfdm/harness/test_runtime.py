import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]

# In a fresh process: where a 20 MiB tensor's memory comes from (glibc's mallinfo2: bytes in mmapped blocks),
# then an update's pattern, tensors of several sizes (MiB of float32) written and freed every step, and the
# page faults of a warm step.
PROBE = """
import ctypes, json, resource, sys, torch
from ccfdm.harness.runtime import retain_freed_memory

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                     "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
took = retain_freed_memory() if sys.argv[1] == "retain" else None
mmapped_before = libc.mallinfo2().hblkhd
block = torch.ones(20 << 18)
mmapped_mib = (libc.mallinfo2().hblkhd - mmapped_before) / 2**20
del block
SIZES_MIB = (1, 3, 8, 20, 30, 12, 5)
def step():
    tensors = [torch.ones(n << 18) for n in SIZES_MIB]
    del tensors
step(); step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    step()
faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10
print(json.dumps({"took": took, "mmapped_mib": mmapped_mib, "faults": faults, "pages": sum(SIZES_MIB) * 256}))
"""


def probe(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], cwd=ROOT, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_freed_memory_is_retained_and_reused_without_page_faults():
    default, retained = probe("default"), probe("retain")
    assert retained["took"] is True
    # glibc unmaps a 20 MiB block on free by default (it is mmapped); retained, it comes from the heap.
    assert default["mmapped_mib"] >= 20 and retained["mmapped_mib"] == 0
    # A warm step reuses the freed blocks: far fewer faults than the pages it writes. (glibc's default
    # ranged from under 1% to 85% of them here, depending on what the heap held before.)
    assert retained["faults"] < 0.25 * retained["pages"], retained
