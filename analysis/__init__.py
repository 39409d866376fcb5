"""Tables and figures regenerated from run records (`make table`, `make curves`).

This package reads only files (run directories, shipped reference CSVs) and never imports torch
or any agent code, so it runs on any machine with pandas, numpy, scipy and matplotlib. From the
harness it takes the facts it shares with training, all standard-library modules: the protocol's
tasks and budgets, the agent registry and the run-record reader.

Modules:
    runs      load our run directories into one tidy DataFrame, with validation and skip reasons
    collect   what the table and the figures read (runs, published curves, the paper's numbers), once
    external  import published learning curves in the DrQ-v2 CSV format
    stats     IQM, stratified bootstrap CIs, probability of improvement (Agarwal et al. 2021)
    table     `python -m analysis.table`: Table 1 (md, tex, csv) and interval estimates
    curves    `python -m analysis.curves`: learning curves and the paper's Fig. 3
"""

from pathlib import Path

from ccfdm.harness.agent_registry import agent_names, focus_agents, own_protocol_agents
from ccfdm.harness.benchmark import PAPER_TASKS, TABLE_BUDGETS

# The paper's six tasks in its row order, and the table's budgets: the protocol's facts.
TASKS = PAPER_TASKS
BUDGETS = TABLE_BUDGETS

# Method labels of our harness that always get a column (a column with no run says "no run",
# which is the point: it shows what is left to reproduce). Labels found in runs are added after.
# Agents on a protocol of their own (drqv2) are no Table 1 column: their runs sit beside the published curves.
OWN_PROTOCOL_AGENTS = tuple(own_protocol_agents())
DEFAULT_METHODS = tuple(a for a in agent_names() if a not in OWN_PROTOCOL_AGENTS)  # the registry
# The presets of the method under study (ccfdm, ccfdm_code): the probability of improvement is reported of
# every label built on one of them (ablations included) over every other method.
FOCUS_AGENTS = tuple(focus_agents())


def is_focus_label(label: str) -> bool:
    """A method label `<agent>[+<ablation>...]` whose agent is a preset of the method under study."""
    return label.partition("+")[0] in FOCUS_AGENTS

# Columns of the paper's own numbers (results/reference/paper_table1.csv), in the paper's order.
PAPER_METHODS = ("CCFDM", "DrQ", "SAC-CURL", "PlaNet", "SAC-AE", "SLAC", "SAC-Pixel", "SAC-State")
# Our agents whose method the paper's Table 1 has a column of.
PAPER_COLUMN_OF = {**{preset: "CCFDM" for preset in FOCUS_AGENTS}, "curl": "SAC-CURL", "drq": "DrQ",
                   "sac_pixel": "SAC-Pixel", "sac_state": "SAC-State"}

# Said under Table 1 and under the paper's Fig. 3.
SAC_PIXEL_CAVEAT = ("SAC-Pixel (paper): the CCFDM paper's SAC-pixel column copies CURL's Table 1, whose pixel-SAC "
                    "means are the same at 100k and 500k on all six tasks and come with no stated protocol (network, "
                    "batch, augmentation, evaluation); our `sac_pixel` follows this suite's protocol, so a gap to "
                    "that column is not a measured shortfall of either.")

# DMC returns are in [0, 1000]; normalised scores divide by this.
MAX_RETURN = 1000.0


def reference_dir() -> Path:
    """`results/reference` of the current directory, else of the repository holding this package."""
    here = Path("results/reference")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[1] / "results" / "reference"


def add_input_options(parser, out_help: str) -> None:
    """The options `analysis.table` and `analysis.curves` share: where runs, the paper and curves are."""
    parser.add_argument("--runs", nargs="+", type=Path, default=None, metavar="ROOT",
                        help="run roots, searched recursively for meta.json (default: results/runs)")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR", help=out_help)
    parser.add_argument("--paper", type=Path, default=None, metavar="FILE",
                        help="the paper's Table 1 (default: results/reference/paper_table1.csv)")
    parser.add_argument("--external", nargs="+", type=Path, default=[], metavar="FILE",
                        help="extra published curves in the DrQ-v2 CSV format")
    parser.add_argument("--no-external", action="store_true",
                        help="leave out the shipped DrQ-v2 curves (results/reference/drqv2_curves)")


def check_input_options(parser, args) -> None:
    """Defaults and checks of the shared options; errors name the option at fault."""
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out: {args.out} is a file, not a directory")
    if args.runs is None:
        args.runs = [Path("results/runs")]
    else:
        for root in args.runs:
            if not root.is_dir():
                parser.error(f"--runs: no such directory: {root}")
    for path in args.external:
        if not path.is_file():
            parser.error(f"--external: no such file: {path}")
    if args.paper is None:
        args.paper = reference_dir() / "paper_table1.csv"
    if not args.paper.is_file():
        parser.error(f"--paper: no such file: {args.paper}")
