import platform
import subprocess
import sys

import pytest

# Page faults while SFAM's fast path scores two batches after a warm-up one.
SCORING = """
import resource, sys, torch
from anomon_forensics.allocator import keep_freed_memory
from anomon_forensics.models.sfam import PredNet, SfamConfig
from anomon_forensics.scoring.dssim import DssimScorer
if sys.argv[1] == "tuned":
    assert keep_freed_memory()
torch.set_num_threads(1)
config = SfamConfig.preset("fast")
scorer = DssimScorer(PredNet(config), torch.linspace(-1, 1, 15))
frames, target = torch.rand(8, 4, 3, 48, 64), torch.rand(8, 3, 48, 64)
actions = torch.zeros(8, 4)
scorer.curves(frames, actions, target)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(2):
    scorer.curves(frames, actions, target)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def page_faults(setting: str) -> int:
    done = subprocess.run(
        [sys.executable, "-c", SCORING, setting], capture_output=True, text=True, check=True
    )
    return int(done.stdout)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's malloc only")
def test_kept_memory_spares_the_scorer_most_page_faults() -> None:
    # Untuned, glibc hands the scorer's freed blocks back and maps them in afresh.
    assert page_faults("tuned") * 4 < page_faults("default")
