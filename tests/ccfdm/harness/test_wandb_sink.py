"""W&B as a view of the CSV records (`logger.wandb=true`): the offline run files, read back with wandb's own reader
(`wandb leet inspect --json`, one JSON object per record of the .wandb log), hold the rows of train.csv and eval.csv
once each, across a kill and a resume, under the run's label, cell and config; without the package the run is
refused in one line."""

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from ccfdm.harness import tensorboard_sink, wandb_sink
from ccfdm.harness.hydra_config import compose

ROOT = Path(__file__).resolve().parents[3]
WANDB_CLI = Path(sys.executable).with_name("wandb")
BASE = ["agent=ccfdm", "task=cartpole_swingup", "seed=2", "env_steps=100000", "run_dir=_"]


def segments(run_dir: Path) -> list[dict]:
    """Each launch's offline W&B run in <run_dir>/wandb/, oldest first: its run record and its history rows."""
    out = []
    for path in sorted((run_dir / wandb_sink.WANDB_DIR).glob("offline-run-*")):
        text = subprocess.run([str(WANDB_CLI), "leet", "inspect", "--json", str(path)], capture_output=True,
                              text=True, timeout=120, check=True).stdout
        records = [json.loads(line) for line in text.splitlines() if line.strip()]
        out.append({"run": next(r["run"] for r in records if r["type"] == "run"),
                    "history": [r["history"]["item"] for r in records if r["type"] == "history"],
                    "exit": next((r["exit"] for r in records if r["type"] == "exit"), None)})
    return out


def logged(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(env_step, value)] over every segment of the run, in the order they were logged."""
    series: dict[str, list[tuple[int, float]]] = {}
    for seg in segments(run_dir):
        for item in seg["history"]:
            for tag, value in item.items():
                if not tag.startswith("_") and tag != "env_step":
                    series.setdefault(tag, []).append((int(item["env_step"]), float(value)))
    return series


def column(path: Path, name: str) -> list[tuple[int, float]]:
    with open(path, newline="") as f:
        return [(int(float(r["env_step"])), float(r[name])) for r in csv.DictReader(f) if r.get(name) not in ("", None)]


def test_name_group_and_tags_come_from_the_label_the_cell_a_sweep_and_a_study():
    plain = OmegaConf.to_container(compose(BASE), resolve=True)
    assert wandb_sink.identity(plain) == {"name": "cartpole_swingup/ccfdm/100k/seed2",
                                          "group": "cartpole_swingup/ccfdm/100k",
                                          "tags": ["cartpole_swingup", "ccfdm", "100k"]}
    ablated = OmegaConf.to_container(compose(BASE + ["ablation=no_curiosity", "logger.wandb_group=paper_grid"]),
                                     resolve=True)
    assert wandb_sink.identity(ablated)["group"] == "paper_grid"
    assert wandb_sink.identity(ablated)["tags"] == ["cartpole_swingup", "ccfdm+no_curiosity", "100k"]
    trial = OmegaConf.to_container(compose(BASE + ["+optuna.study=ccfdm-cartpole_swingup-1k", "+optuna.trial=4"]),
                                   resolve=True)
    assert wandb_sink.identity(trial)["group"] == "ccfdm-cartpole_swingup-1k"
    assert wandb_sink.identity(trial)["name"] == "cartpole_swingup/ccfdm/100k/seed2/trial4"


def test_the_logger_keys_change_no_fingerprint():
    from ccfdm.harness.provenance import config_fingerprint

    def fingerprint(*extra):
        return config_fingerprint(OmegaConf.to_container(compose(BASE + list(extra)), resolve=True))

    assert fingerprint() == fingerprint("logger.wandb=true", "logger.wandb_group=g", "logger.wandb_project=p")


def test_without_the_package_logger_wandb_is_refused_in_one_line_before_anything_is_built(tmp_path):
    # sys.modules["wandb"] = None is how Python hides an installed package: `import wandb` fails, find_spec is None
    code = "import runpy, sys; sys.modules['wandb'] = None; runpy.run_module('ccfdm.train', run_name='__main__')"
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-c", code, "profile=tiny", "agent=sac_state", "env_steps=1000",
                           f"run_dir={run_dir}", "logger.wandb=true"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "logger.wandb" in lines[0] and "pip install -e '.[wandb]'" in lines[0], lines
    assert not run_dir.exists()


def test_an_unknown_wandb_mode_names_the_field(monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "sometimes")
    with pytest.raises(ValueError, match=r"logger\.wandb: WANDB_MODE='sometimes'"):
        wandb_sink.validate(compose(BASE + ["logger.wandb=true"]))


def rows(first: int, last: int, every: int = 250):
    """Rows as the loop writes them: train rows every `every` env steps, an evaluation every 1000."""
    for step in range(first, last + 1, every):
        yield "train", {"env_step": step, "agent_step": step // 8, "update": step // 8, "episode": 0,
                        "critic_loss": 1.0 / (1 + step), "fdm_error": 0.5 + step, "steps_per_s": 3.0}
        if step % 1000 == 0:
            yield "eval", {"env_step": step, "agent_step": step // 8, "mean_return": f"{step / 10:.4f}",
                           "std_return": "1.0000", "episode_returns": "1;2", "wall_time_s": "1.0"}


def test_a_resumed_sink_continues_the_same_offline_run_and_logs_each_step_once(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_MODE", raising=False)  # the default: offline
    config = OmegaConf.to_container(compose(BASE + ["logger.wandb=true", f"run_dir={tmp_path}"]), resolve=True)
    first = wandb_sink.WandbSink(tmp_path, config, say=lambda note: None)
    for kind, row in rows(0, 2000):
        getattr(first, f"{kind}_row")(row)
    first.close()
    time.sleep(1.1)  # wandb names a segment's folder by the second it starts
    second = wandb_sink.WandbSink(tmp_path, config, say=lambda note: None)  # a resume from a checkpoint at 1000
    for kind, row in rows(1000, 3000):
        getattr(second, f"{kind}_row")(row)
    second.close()

    segs = segments(tmp_path)
    assert len(segs) == 2 and {s["run"]["run_id"] for s in segs} == {first.run_id}, "one W&B run, two launches"
    assert segs[1]["run"]["resume"] is True
    run = segs[0]["run"]
    assert run["display_name"] == "cartpole_swingup/ccfdm/100k/seed2"
    assert run["run_group"] == "cartpole_swingup/ccfdm/100k"
    assert run["tags"] == ["cartpole_swingup", "ccfdm", "100k"]
    got = {k: v for k, v in run["config"]["update"].items() if not k.startswith("_")}
    assert got == json.loads(json.dumps(config)), "the composed config is the W&B config"
    series = logged(tmp_path)
    assert [s for s, _ in series["eval/mean_return"]] == [0, 1000, 2000, 3000]
    assert [s for s, _ in series[tensorboard_sink.train_tag("critic_loss")]] == list(range(0, 3001, 250))
    assert series["curiosity/fdm_error"][-1] == (3000, 3000.5), "TensorBoard's tags"
    assert "train/episode" not in series and "train/update" not in series, "counters are no scalars"


@pytest.mark.integration
def test_a_killed_and_resumed_run_logs_each_step_once_and_its_scalars_equal_its_csvs(tmp_path, tiny_cfg,
                                                                                       monkeypatch):
    pytest.importorskip("wandb")
    from ccfdm.harness.loop import run

    monkeypatch.delenv("WANDB_MODE", raising=False)
    run_dir = tmp_path / "run"

    def killed_after_its_evaluation_at_2000(env_step, _):  # the checkpoint is at 1000: rows 1000-2000 are redone
        if env_step == 2000:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(tiny_cfg(run_dir, "logger.wandb=true", agent="sac_state", env_steps=3000),
            on_eval=killed_after_its_evaluation_at_2000)
    assert max(s for s, _ in logged(run_dir)["eval/mean_return"]) == 2000, "logged live, past the checkpoint"
    run(tiny_cfg(run_dir, "logger.wandb=true", agent="sac_state", env_steps=3000))

    segs = segments(run_dir)
    assert len(segs) == 2 and segs[0]["run"]["run_id"] == segs[1]["run"]["run_id"]
    assert segs[0]["exit"]["exit_code"] != 0 and segs[1]["exit"].get("exit_code", 0) == 0
    series = logged(run_dir)
    for tag, points in series.items():
        steps = [s for s, _ in points]
        assert steps == sorted(set(steps)), f"{tag}: a step logged twice or out of order"
    for tag, path, name in (("eval/mean_return", "eval.csv", "mean_return"),
                            ("eval/std_return", "eval.csv", "std_return"),
                            (tensorboard_sink.train_tag("critic_loss"), "train.csv", "critic_loss")):
        got, want = series[tag], column(run_dir / path, name)
        assert [s for s, _ in got] == [s for s, _ in want], f"{tag}: the steps of {path}"
        assert [v for _, v in got] == pytest.approx([v for _, v in want], rel=1e-6), f"{tag}: the values of {path}"
    assert [s for s, _ in series["eval/mean_return"]] == [0, 1000, 2000, 3000]
