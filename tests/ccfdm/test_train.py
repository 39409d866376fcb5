"""The training loop on real dm_control: records, exact kill-and-resume, bad input, failures."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.faults import FAILPOINT_ENV
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.loop import RunFailed, run
from ccfdm.harness.run_record import sealed_meta_text
from ccfdm.harness.validation import validate
from tests.ccfdm.test_determinism import pinned_overrides
from tests.run_checks import assert_finished_run

ROOT = Path(__file__).resolve().parents[2]


def read_eval(run_dir):
    with open(Path(run_dir) / "eval.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.integration
def test_short_real_run_writes_all_records(tmp_path, tiny_cfg):
    run_dir = tmp_path / "run"
    record = run(tiny_cfg(run_dir, env_steps=2000))
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["end_time"]
    for key in ("commit", "dirty", "versions", "device", "host", "seed", "start_time", "gl_renderer", "shadow_size"):
        assert key in meta, key
    assert set(meta["versions"]) >= {"torch", "mujoco", "dm_control", "python"}
    assert meta["shadow_size"] == 1024 and meta["action_repeat"] == 8
    assert set(meta["conv_compute"]) == {"chunk", "channels_last", "autocast"} and meta["conv_compute_source"]
    [segment] = meta["segments"]
    assert segment["commit"] == meta["commit"] and segment["env_steps"] == [0, 2000] and segment["end"]
    assert meta["threads"] == segment["threads"] == torch.get_num_threads() and segment["cpu_platform"]
    rows = read_eval(run_dir)
    assert [int(r["env_step"]) for r in rows] == [0, 1000, 2000]
    assert [int(r["agent_step"]) for r in rows] == [0, 125, 250]
    assert all(len(r["episode_returns"].split(";")) == 1 for r in rows)
    train_rows = list(csv.DictReader((run_dir / "train.csv").read_text().splitlines()))
    assert train_rows and {"critic_loss", "actor_loss", "alpha", "entropy", "steps_per_s"} <= set(train_rows[0])
    assert (run_dir / "config.yaml").exists() and record.checkpoint_path.exists()
    # a finished run is never re-run or overwritten
    before = (run_dir / "eval.csv").read_bytes()
    run(tiny_cfg(run_dir, env_steps=2000))
    assert (run_dir / "eval.csv").read_bytes() == before


@pytest.mark.integration
def test_state_agent_runs(tmp_path, tiny_cfg):
    run(tiny_cfg(tmp_path / "state", agent="sac_state"))
    assert_finished_run(tmp_path / "state", 1000, [0, 1000])


def train_pinned(run_dir, agent, failpoint=None):
    """The agent's pinned run (tests/ccfdm/test_determinism.py) as `python -m ccfdm.train` trains it, at one
    thread as the pinned runs train; `failpoint`: a kill set in ccfdm.harness.faults."""
    env = {k: v for k, v in os.environ.items() if k != FAILPOINT_ENV} | {"OMP_NUM_THREADS": "1"}
    if failpoint:
        env[FAILPOINT_ENV] = failpoint
    return subprocess.run([sys.executable, "-m", "ccfdm.train", *pinned_overrides(run_dir, agent)], cwd=ROOT,
                          capture_output=True, text=True, env=env, timeout=600)


@pytest.mark.integration
@pytest.mark.parametrize("agent", agent_names())
def test_kill_and_resume_gives_the_uninterrupted_run(tmp_path, agent, pinned_run):
    # SIGKILL once the last evaluation has played its episodes, its row not yet written: after the checkpoint at the
    # first episode end past 960 env steps, with the second episode trained beyond it. The uninterrupted run is the
    # agent's pinned run, trained once per test session (tests/conftest.py).
    killed = tmp_path / "killed"
    died = train_pinned(killed, agent, failpoint="evaluation.row@3")
    assert died.returncode == -signal.SIGKILL, died.stderr[-2000:]
    assert json.loads((killed / "meta.json").read_text())["status"] == "running"
    assert [int(r["env_step"]) for r in read_eval(killed)] == [0, 960]
    resumed = train_pinned(killed, agent)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    meta = json.loads((killed / "meta.json").read_text())
    assert meta["status"] == "finished" and 960 < meta["resumed_at_env_step"] < 1920
    first, second = meta["segments"]
    assert first["env_steps"][0] == 0 and second["env_steps"] == [meta["resumed_at_env_step"], 1920]
    assert first["env_steps"][1] == second["env_steps"][0], "the first segment ends at the checkpoint resumed from"
    reference = pinned_run(agent).dir
    a, b = read_eval(reference), read_eval(killed)
    assert [int(r["env_step"]) for r in b] == [0, 960, 1920], "each eval step exactly once"
    assert [r["episode_returns"] for r in a] == [r["episode_returns"] for r in b]
    # train.csv too: the logging window's partial sums are in the checkpoint, so the first row after the resume
    # averages the same updates as the uninterrupted run's (timing columns aside)
    rows = [list(csv.DictReader((d / "train.csv").read_text().splitlines())) for d in (reference, killed)]
    untimed = [[{k: v for k, v in r.items() if k != "steps_per_s"} for r in rs] for rs in rows]
    assert untimed[0] == untimed[1]
    assert any(int(r["env_step"]) > meta["resumed_at_env_step"] for r in rows[1]), "a train.csv row after the resume"


STATE_ARGS = ["profile=tiny", "agent=sac_state", "task=cartpole_swingup", "train.progress=false",
              "train.tensorboard=false"]


@pytest.mark.integration
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_sigint_end_the_run_as_interrupted_in_one_line_and_it_resumes(tmp_path, sig, code):
    run_dir = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "ccfdm.train", *STATE_ARGS, "env_steps=400000",
                             f"run_dir={run_dir}"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    while time.time() < deadline and not (run_dir / "eval.csv").exists():  # training has started
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(sig)
    sent = time.time()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code and time.time() - sent < 10
    assert "Traceback" not in err.decode()
    assert f"interrupted by {sig.name} at env step" in err.decode().strip().splitlines()[-1]
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "interrupted" and meta["failure"]["last_good_checkpoint_env_step"] is not None


@pytest.mark.integration
def test_a_nan_critic_loss_fails_the_run_naming_it_before_the_physics_sees_a_nan_action(tmp_path):
    # The failpoint poisons one sampled batch's rewards (a corrupted replay), so the critic loss and then the weights
    # turn NaN: the next action is NaN, which the physics would refuse (mjWARN_BADCTRL) before any train.csv row
    # showed the loss.
    run_dir = tmp_path / "nan"
    env = {**os.environ, "CCFDM_FAILPOINT": "replay.reward@30"}
    proc = subprocess.run([sys.executable, "-m", "ccfdm.train", *STATE_ARGS, "env_steps=3000", f"run_dir={run_dir}"],
                          cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "non-finite critic_loss=nan" in proc.stderr.strip().splitlines()[-1]
    failure = json.loads((run_dir / "meta.json").read_text())["failure"]
    assert failure["loss"] == "critic_loss" and failure["update"] >= 30
    state = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=False)
    assert state["counters"]["env_step"] == failure["last_good_checkpoint_env_step"]


@pytest.mark.parametrize("override, field", [
    ("agent.batch_size=0", "agent.batch_size"),
    ("agent.batch_size=-4", "agent.batch_size"),
    ("train.replay_capacity=4", "train.replay_capacity"),
    ("action_repeat=0", "action_repeat"),
    ("env_steps=-1000", "env_steps"),
    ("train.eval_every_env_steps=3000", "train.eval_every_env_steps"),  # does not divide 1000
    ("train.eval_every_env_steps=1004", "train.eval_every_env_steps"),  # not a multiple of AR 8
    ("env_steps=1004", "env_steps"),
    ("train.eval_episodes=0", "train.eval_episodes"),
    ("agent.augmentation=flip", "agent.augmentation"),
    ("agent.critic_tau=1.5", "agent.critic_tau"),
    ("env.gl=vulkan", "env.gl"),
    ("train.warmup_agent_steps=0", "train.warmup_agent_steps"),
    ("agent.discount=2", "agent.discount"),
    ("agent.hidden_dim=0", "agent.hidden_dim"),
    ("train.replay_device=gpu", "train.replay_device"),
    ("train.checkpoint_every_minutes=0", "train.checkpoint_every_minutes"),
    ("train.checkpoint_every_minutes=soon", "train.checkpoint_every_minutes"),
])
def test_invalid_values_name_the_field_before_any_build(tmp_path, tiny_cfg, override, field, monkeypatch):
    import ccfdm.harness.loop

    def no_env(*a, **k):
        raise AssertionError("an environment was built before validation")

    monkeypatch.setattr(ccfdm.harness.loop, "DMCEnv", no_env)
    cfg = tiny_cfg(tmp_path / "bad", override)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        run(cfg)
    assert not (tmp_path / "bad" / "meta.json").exists()


def test_unknown_task_lists_valid_tasks(tmp_path, tiny_cfg):
    with pytest.raises(ValueError, match=r"task: unknown dm_control task 'cartpole_spin'.*cartpole_swingup"):
        validate(tiny_cfg(tmp_path, "task=cartpole_spin", "action_repeat=8"))


def test_unknown_agent_lists_valid_agents():
    with pytest.raises(ValueError, match=r"agent: unknown agent 'sac_magic'; valid agents: .*sac_pixel"):
        compose(["agent=sac_magic"])


def test_unknown_agent_on_the_command_line_lists_valid_agents():
    out = subprocess.run([sys.executable, "-m", "ccfdm.train", "agent=sac_magic"],
                         cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 2 and "sac_pixel" in out.stderr and "sac_state" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_unknown_key_is_one_line_exit_2_and_help_lists_only_real_agents():
    out = subprocess.run([sys.executable, "-m", "ccfdm.train", "agent=sac_state", "agent.no_such_key=1"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 2 and "agent.no_such_key" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = subprocess.run([sys.executable, "-m", "ccfdm.train", "--help"], cwd=ROOT, capture_output=True, text=True)
    agents_line = next(line for line in out.stdout.splitlines() if line.startswith("Agents:"))
    assert "ccfdm" in agents_line and "sac_state" in agents_line and "_sac_core" not in out.stdout


def test_task_without_protocol_action_repeat_asks_for_one(tmp_path, tiny_cfg):
    with pytest.raises(Exception, match="action_repeat"):
        validate(tiny_cfg(tmp_path, "task=hopper_hop"))


@pytest.mark.integration
def test_other_dm_control_task_by_name(tmp_path, tiny_cfg):
    run(tiny_cfg(tmp_path / "hop", "task=hopper_stand", "action_repeat=4", agent="sac_state"))
    meta = json.loads((tmp_path / "hop" / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["action_repeat"] == 4
    rows = assert_finished_run(tmp_path / "hop", 1000, [0, 1000])
    assert [int(r["agent_step"]) for r in rows] == [0, 250], "1000 env steps at action repeat 4"


def test_corrupt_checkpoint_is_a_clear_error_and_nothing_is_deleted(tmp_path, tiny_cfg):
    run_dir = tmp_path / "corrupt"
    cfg = tiny_cfg(run_dir)
    from omegaconf import OmegaConf

    from ccfdm.harness.provenance import config_fingerprint
    from ccfdm.harness.run_record import RunRecord

    rec = RunRecord(run_dir)
    rec.write_meta(status="running", config_fingerprint=config_fingerprint(OmegaConf.to_container(cfg, resolve=True)))
    rec.checkpoint_dir.mkdir(parents=True)
    rec.checkpoint_path.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt"):
        run(cfg)
    assert rec.checkpoint_path.read_bytes() == b"not a checkpoint"


def test_different_config_in_an_existing_run_dir_is_refused(tmp_path, tiny_cfg):
    from ccfdm.harness.run_record import RunRecord

    rec = RunRecord(tmp_path / "taken")
    rec.write_meta(status="running", config_fingerprint="0123456789abcdef")
    with pytest.raises(ValueError, match="run_dir: .* different config"):
        run(tiny_cfg(tmp_path / "taken"))


@pytest.mark.integration
def test_non_finite_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, tiny_cfg, monkeypatch):
    from ccfdm.harness.sac import SACAgent

    real_update = SACAgent.update

    def poisoned(self, replay, env_step):
        metrics = real_update(self, replay, env_step)
        if env_step >= 1400:
            metrics["critic_loss"] = torch.tensor(float("nan"))
        return metrics

    monkeypatch.setattr(SACAgent, "update", poisoned)
    run_dir = tmp_path / "nan"
    with pytest.raises(RunFailed, match="critic_loss"):
        run(tiny_cfg(run_dir, env_steps=2000))
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "failed"
    assert meta["failure"]["loss"] == "critic_loss" and meta["failure"]["env_step"] >= 1400
    assert meta["failure"]["last_good_checkpoint_env_step"] == 1000
    state = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=False)
    assert state["counters"]["env_step"] == 1000


@pytest.mark.skipif(__import__("torch").cuda.device_count() >= 8, reason="this machine has a cuda:7")
@pytest.mark.parametrize("device", ["cuda", "cuda:7"])
def test_a_cuda_device_that_is_not_there_is_refused_before_any_build(tmp_path, tiny_cfg, device):
    import torch

    if device == "cuda" and torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    with pytest.raises(ValueError, match=r"^device: .*(sees no CUDA device; available: cpu|CUDA device\(s\))"):
        run(tiny_cfg(tmp_path / "gpu", f"device={device}"))
    assert not (tmp_path / "gpu").exists()


def test_run_dir_that_is_a_file_is_refused(tmp_path, tiny_cfg):
    path = tmp_path / "a_file"
    path.write_text("x")
    with pytest.raises(ValueError, match="run_dir: .* is a file"):
        run(tiny_cfg(path))
    assert path.read_text() == "x"


def test_corrupt_meta_or_eval_csv_names_the_file(tmp_path, tiny_cfg):
    from ccfdm.harness.validation import ConfigError

    bad_meta = tmp_path / "bad_meta"
    bad_meta.mkdir()
    (bad_meta / "meta.json").write_text("{not json")
    with pytest.raises(ConfigError, match=r"meta\.json: not valid JSON"):
        run(tiny_cfg(bad_meta))
    assert (bad_meta / "meta.json").read_text() == "{not json"


@pytest.mark.integration
def test_a_checkpoint_without_record_digests_is_refused_and_nothing_is_cut(tmp_path, tiny_cfg):
    run_dir = tmp_path / "run"
    run(tiny_cfg(run_dir, agent="sac_state"))
    meta = json.loads((run_dir / "meta.json").read_text())
    (run_dir / "meta.json").write_text(sealed_meta_text({**meta, "status": "running"}))  # as a killed run leaves it
    ckpt = run_dir / "checkpoints" / "latest.pt"
    state = torch.load(ckpt, weights_only=False)
    del state["records"]  # as a suite before the record digests wrote it
    torch.save(state, ckpt)
    before = {name: (run_dir / name).read_bytes() for name in ("eval.csv", "train.csv")}
    with pytest.raises(ValueError, match=r"checkpoint: .*latest\.pt was written by an earlier suite"):
        run(tiny_cfg(run_dir, agent="sac_state"))
    assert {name: (run_dir / name).read_bytes() for name in before} == before


@pytest.mark.integration
def test_truncated_checkpoint_is_one_line_and_meta_keeps_the_last_good_step(tmp_path):
    from tests.tiny_configs import make_tiny_cfg

    run_dir = tmp_path / "run"
    run(make_tiny_cfg(run_dir, agent="sac_state"))
    meta_path = run_dir / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["status"] = "running"  # as a killed run leaves it (sealed, as the trainer writes it)
    meta_path.write_text(sealed_meta_text(meta))
    ckpt = run_dir / "checkpoints" / "latest.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:1000])
    before = meta_path.read_text()
    overrides = ["profile=tiny", "agent=sac_state", "task=cartpole_swingup", "seed=3", "env_steps=1000",
                 f"run_dir={run_dir}", "train.progress=false"]  # make_tiny_cfg's, on the command line
    proc = subprocess.run([sys.executable, "-m", "ccfdm.train", *overrides], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[2], timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "corrupt or unreadable" in proc.stderr
    assert meta_path.read_text() == before, "meta.json keeps the last good state"
    assert meta["segments"][-1]["env_steps"][1] == 1000


def test_a_fault_during_training_keeps_its_traceback_and_marks_the_run_failed(tmp_path, tiny_cfg, monkeypatch):
    from ccfdm.harness.sac import SACAgent
    from ccfdm.harness.validation import ConfigError

    def broken(self, replay, env_step):
        raise ValueError("a bug inside the update")

    monkeypatch.setattr(SACAgent, "update", broken)
    with pytest.raises(ValueError, match="a bug inside the update") as info:
        run(tiny_cfg(tmp_path / "fault", agent="sac_state"))
    assert not isinstance(info.value, ConfigError), "not reported as bad input"
    meta = json.loads((tmp_path / "fault" / "meta.json").read_text())
    assert meta["status"] == "failed" and "a bug inside the update" in meta["failure"]["error"]


def test_an_exit_asked_from_outside_marks_the_run_interrupted_and_a_resume_clears_it(tmp_path, tiny_cfg):
    # submitit's time-limit handler calls sys.exit inside whatever the run is doing; the checkpoint on disk
    # is intact, so the run is interrupted (a re-launch resumes it), not failed (a re-launch leaves it alone)
    def exit_at_2000(env_step, _):
        if env_step == 2000:
            raise SystemExit(-1)

    with pytest.raises(SystemExit):
        run(tiny_cfg(tmp_path / "r", agent="sac_state", env_steps=3000), on_eval=exit_at_2000)
    meta = json.loads((tmp_path / "r" / "meta.json").read_text())
    assert meta["status"] == "interrupted" and meta["failure"]["error"] == "SystemExit: -1"
    run(tiny_cfg(tmp_path / "r", agent="sac_state", env_steps=3000))
    meta = json.loads((tmp_path / "r" / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["failure"] is None
    assert len(meta["segments"]) == 2 and meta["segments"][1]["env_steps"][0] >= 1000, "resumed, not restarted"
    assert_finished_run(tmp_path / "r", 3000, [0, 1000, 2000, 3000])  # each evaluation once across the two


def test_a_budget_without_updates_says_so(tmp_path, tiny_cfg, capsys):
    from ccfdm.harness.validation import warnings_for

    [note] = warnings_for(tiny_cfg(tmp_path / "r", "train.warmup_agent_steps=125"))
    assert "makes no update" in note
    assert warnings_for(tiny_cfg(tmp_path / "r")) == []


@pytest.mark.integration
def test_a_stop_file_checkpoints_at_the_episode_end_and_the_run_resumes_to_the_same_end(tmp_path, tiny_cfg):
    from ccfdm.harness.loop import RunStopped

    ref_dir, stopped_dir = tmp_path / "reference", tmp_path / "stopped"
    run(tiny_cfg(ref_dir, agent="sac_state", env_steps=3000))

    def ask_to_stop(env_step, _):
        if env_step == 1000:
            (stopped_dir / "STOP").write_text("")

    with pytest.raises(RunStopped):
        run(tiny_cfg(stopped_dir, agent="sac_state", env_steps=3000), on_eval=ask_to_stop)
    meta = json.loads((stopped_dir / "meta.json").read_text())
    assert meta["status"] == "interrupted" and not (stopped_dir / "STOP").exists()
    assert meta["segments"][0]["env_steps"] == [0, 1000], "checkpointed where it stopped: nothing to redo"
    run(tiny_cfg(stopped_dir, agent="sac_state", env_steps=3000))
    meta = json.loads((stopped_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["segments"][1]["env_steps"] == [1000, 3000]
    assert [r["episode_returns"] for r in read_eval(stopped_dir)] == [r["episode_returns"] for r in read_eval(ref_dir)]


def test_a_wall_time_checkpoint_is_due_at_the_last_episode_end_before_the_interval_passes():
    from ccfdm.harness.loop import wall_checkpoint_due

    assert not wall_checkpoint_due(since_checkpoint_s=14 * 60, episode_s=5 * 60, every_minutes=20)
    assert wall_checkpoint_due(since_checkpoint_s=15 * 60, episode_s=5 * 60, every_minutes=20)
    assert wall_checkpoint_due(since_checkpoint_s=25 * 60, episode_s=5 * 60, every_minutes=20), "late: due at once"
    assert not wall_checkpoint_due(since_checkpoint_s=10 ** 6, episode_s=10 ** 6, every_minutes=None)


@pytest.mark.integration
def test_wall_time_checkpoints_land_on_episode_ends_and_keep_the_fingerprint(tmp_path, tiny_cfg, monkeypatch):
    from ccfdm.harness.loop import Trainer

    steps = []
    checkpoint = Trainer.checkpoint
    monkeypatch.setattr(Trainer, "checkpoint", lambda self: (steps.append(self.env_step), checkpoint(self)))
    often, steps_only = tmp_path / "often", tmp_path / "steps_only"
    run(tiny_cfg(often, "train.checkpoint_every_env_steps=1000000", "train.checkpoint_every_minutes=1e-9",
                 agent="sac_state", env_steps=3000))
    assert steps == [0, 1000, 2000, 3000], "every episode end is past so short an interval"
    run(tiny_cfg(steps_only, "train.checkpoint_every_env_steps=1000000", "train.checkpoint_every_minutes=null",
                 agent="sac_state", env_steps=3000))
    assert steps[4:] == [0, 3000], "without it: the start and the budget"
    fingerprints = [json.loads((d / "meta.json").read_text())["config_fingerprint"] for d in (often, steps_only)]
    assert fingerprints[0] == fingerprints[1], "when a run checkpoints does not change what it computes"
    returns = [[r["episode_returns"] for r in read_eval(d)] for d in (often, steps_only)]
    assert returns[0] == returns[1], "nor what it scores"


def test_train_csv_rows_are_means_over_the_logging_window():
    from ccfdm.harness.loop import MetricWindow

    window = MetricWindow()
    window.add({"critic_loss": torch.tensor(1.0), "actor_loss": torch.tensor(4.0)})
    window.add({"critic_loss": torch.tensor(3.0)})  # an update without an actor step
    assert window.means() == {"critic_loss": 2.0, "actor_loss": 4.0}
    assert window.means() == {}, "each row starts a new window"
    window.add({"critic_loss": torch.tensor(float("nan"))})
    window.add({"critic_loss": torch.tensor(1.0)})
    assert window.means(reset=False)["critic_loss"] != window.means(reset=False)["critic_loss"], "NaN survives"
