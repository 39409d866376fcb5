"""Tables and figures regenerated from run records (issue 4: `make table`, `make curves`).

This package reads only files (run directories, shipped reference CSVs) and never imports torch
or any agent code, so it runs on any machine with pandas, numpy, scipy and matplotlib.

Modules:
    runs      load our run directories into one tidy DataFrame, with validation and skip reasons
    external  import published learning curves in the DrQ-v2 CSV format
    stats     IQM, stratified bootstrap CIs, probability of improvement (Agarwal et al. 2021)
    table     `python -m analysis.table`: Table 1 (md, tex, csv) and interval estimates
    curves    `python -m analysis.curves`: learning curves and the paper's Fig. 3
"""

from pathlib import Path

# The paper's Table 1, in the paper's row order.
TASKS = (
    "finger_spin",
    "cartpole_swingup",
    "reacher_easy",
    "cheetah_run",
    "walker_walk",
    "ball_in_cup_catch",
)
# Table 1 shows 500k first, then 100k (as in the paper and in CURL's Table 1).
BUDGETS = (500_000, 100_000)

# Method labels of our harness that always get a column (a column with no run says "no run",
# which is the point: it shows what is left to reproduce). Labels found in runs are added after.
DEFAULT_METHODS = ("ccfdm", "ccfdm_code", "curl", "rad", "drq", "sac_pixel", "sac_state")
# The method whose probability of improvement over the others is reported.
FOCUS_METHOD = "ccfdm"

# Columns of the paper's own numbers (results/reference/paper_table1.csv), in the paper's order.
PAPER_METHODS = ("CCFDM", "DrQ", "SAC-CURL", "PlaNet", "SAC-AE", "SLAC", "SAC-Pixel", "SAC-State")

# DMC returns are in [0, 1000]; normalised scores divide by this.
MAX_RETURN = 1000.0


def reference_dir() -> Path:
    """`results/reference` of the current directory, else of the repository holding this package."""
    here = Path("results/reference")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[1] / "results" / "reference"


def budget_label(env_steps: int) -> str:
    """500000 -> '500k' (0 -> '0')."""
    return f"{env_steps // 1000}k" if env_steps and env_steps % 1000 == 0 else str(env_steps)
