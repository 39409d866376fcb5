"""The layout of a run directory: its files' names, the one path of a run, and finding runs below a folder.

Standard library only, so that the trainer, the sweeps and the analysis share it.

    <run_dir>/config.yaml          the resolved config (Hydra/OmegaConf)
    <run_dir>/meta.json            provenance and status (running / finished / failed / pruned / interrupted;
                                   ccfdm.harness.run_record.record)
    <run_dir>/eval.csv             env_step, agent_step, mean_return, std_return, episode_returns, wall_time_s
                                   (ccfdm.harness.run_record.logs)
    <run_dir>/train.csv            losses, temperature, entropy, steps/s, and what an agent adds
    <run_dir>/checkpoints/         latest.pt + replay chunks (git-ignored; large; ccfdm.harness.checkpoints)
    <run_dir>/tensorboard/         TensorBoard events, a view of the CSVs (git-ignored; ccfdm.harness.tensorboard_sink)
    <run_dir>/rerun/               Rerun recordings (ccfdm.view); final.rrd, a finished run's final agent, is committed

The small records are what gets committed to results/; checkpoints are not.
"""

from __future__ import annotations

from pathlib import Path

from ccfdm.harness.benchmark import budget_label

# The project root (the checkout): git provenance and the portable form of recorded paths.
PROJECT_ROOT = Path(__file__).resolve().parents[3]


# The files of a run directory (see the module docstring) and what they hold.
CONFIG_NAME, META_NAME, EVAL_NAME, TRAIN_NAME = "config.yaml", "meta.json", "eval.csv", "train.csv"


CHECKPOINT_DIR, CHECKPOINT_NAME, REPLAY_DIR = "checkpoints", "latest.pt", "replay"


STOP_NAME = "STOP"  # <run_dir>/STOP: the running trainer checkpoints at its next episode end and exits


FINAL_AGENT_NAME = "final_agent.pt"  # a finished campaign run's networks (no replay)


GENERALIZATION_CSV, GENERALIZATION_JSON = "generalization.csv", "generalization.json"  # by ccfdm.generalize


RERUN_DIR = "rerun"  # Rerun recordings of a run (ccfdm.view); only the final one is committed
FINAL_RECORDING = f"{RERUN_DIR}/final.rrd"  # a finished run's final agent, one episode (ccfdm.view --final)
FINAL_RECORDING_MAX_BYTES = 3 * 2 ** 20


GENERALIZATION_NAMES = (GENERALIZATION_CSV, GENERALIZATION_JSON)


# What results/ commits of a run (never checkpoints or replay).
SMALL_RECORDS = (CONFIG_NAME, META_NAME, EVAL_NAME, TRAIN_NAME, *GENERALIZATION_NAMES)
BINARY_RECORDS = (FINAL_RECORDING,)  # committed as they are: they name no path


STATUSES = ("running", "finished", "failed", "pruned", "interrupted")  # meta.json "status"


def run_dir_for(runs_root, task: str, method: str, env_steps: int, seed: int) -> str:
    """The one layout of run directories: <runs_root>/<task>/<method>/<budget>/seed<k> (budget as 100k, 500k), the
    trainer's default run_dir (under results/runs) and every sweep's. A run dir holds one run: the same command
    resumes it, another config is refused there."""
    return str(Path(str(runs_root)) / task / method / budget_label(int(env_steps)) / f"seed{seed}")


def find_runs(root: Path) -> list[Path]:
    """Every run directory below `root` (a folder holding meta.json, not inside a checkpoint folder), sorted."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(m.parent for m in root.rglob(META_NAME) if CHECKPOINT_DIR not in m.relative_to(root).parts)
