"""The one training loop of the suite (`python -m ccfdm.train`, the sweeps, tuning and the bench run it).

Protocol (docs/protocol.md): budgets and evaluations count env (physics) steps = agent steps x
action repeat; warm-up of `warmup_agent_steps` uniform random actions without updates, then one
update per agent step; evaluation on a grid of env steps that hits 100k and 500k exactly
(10 episodes, deterministic policy, centre crop, extrinsic return, a separate environment).

Re-running the same command with the same run_dir resumes from the last checkpoint exactly
(networks, optimizers, replay, RNG states, counters); a finished run is left as it is.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from ccfdm.harness import compute as compute_lib
from ccfdm.harness import faults, interrupts, tensorboard_sink, validation, wandb_sink
from ccfdm.harness.benchmark import EVAL_SEED_OFFSET, evaluate_policy
from ccfdm.harness.envs import DMCEnv, configure_gl, env_kwargs, gl_renderer_string
from ccfdm.harness.hydra_config import method_label
from ccfdm.harness.provenance import config_fingerprint, run_threads
from ccfdm.harness.replay import FrameReplay
from ccfdm.harness.run_record import DISK_FULL_ERRNOS, RunRecord
from ccfdm.harness.runtime import (
    base_meta,
    global_rng_state,
    resolve_device,
    retain_freed_memory,
    seed_everything,
    set_global_rng_state,
)
from ccfdm.harness.validation import ConfigError


class RunFailed(RuntimeError):
    pass


class AlreadyFinished(Exception):
    pass


class RunInterrupted(KeyboardInterrupt):
    """SIGINT, or SIGTERM (Slurm's) as `ccfdm.train` raises it (KeyboardInterrupt("SIGTERM")): the run stopped at
    once with status "interrupted", its last checkpoint kept; the same command resumes it. One line for the user.
    A KeyboardInterrupt still, for callers that stop on one (sweeps.tune marks the trial interrupted)."""


class RunOutOfSpace(RunFailed):
    """A write of the run found no space left: status "interrupted", the previous checkpoint intact; once space is
    freed the same command resumes it. The message names the path. `ccfdm.train` exits with `exit_code`."""

    exit_code = 4


class RunStopped(Exception):
    """The run was asked to stop (<run_dir>/STOP) and did, at an episode end, right after a checkpoint:
    resuming it loses nothing. Its status becomes "interrupted"."""


class RunPruned(Exception):
    """Raised by an on_eval callback to stop the run early on its caller's decision (an Optuna pruner):
    the run's status becomes "pruned", not failed."""


class MetricWindow:
    """Each update's metrics summed on the device since the last train.csv row, read as means once per row
    (one host sync per row, none per update). A metric some updates skip (the actor's, every
    agent.actor_update_every updates) is averaged over the updates that produced it."""

    def __init__(self):
        self.sums: dict[str, torch.Tensor] = {}
        self.counts: dict[str, int] = {}

    def add(self, metrics: dict[str, torch.Tensor]) -> None:
        for name, value in metrics.items():
            value = value.detach().float()
            self.sums[name] = self.sums[name] + value if name in self.sums else value.clone()
            self.counts[name] = self.counts.get(name, 0) + 1

    def state_dict(self) -> dict:
        """The partial sums of the row being summed, for checkpoints: a resumed run's next row then averages the
        same updates as an uninterrupted run's."""
        return {"sums": {n: v.detach().cpu() for n, v in self.sums.items()}, "counts": dict(self.counts)}

    def load_state_dict(self, state: dict, device) -> None:
        self.sums = {n: v.to(device) for n, v in state["sums"].items()}
        self.counts = dict(state["counts"])

    def means(self, reset: bool = True) -> dict[str, float]:
        if not self.sums:
            return {}
        names = list(self.sums)
        values = torch.stack([self.sums[n] / self.counts[n] for n in names]).tolist()
        if reset:
            self.sums, self.counts = {}, {}
        return dict(zip(names, values))


@dataclass
class EvalView:
    """What an evaluation hook sees after an evaluation: the agent as evaluated, the evaluation environment (its
    RNG state before the evaluation: `rng_before`; a hook that replays episodes restores the state it found), the
    run's config, its env step and config fingerprint."""

    agent: object
    eval_env: DMCEnv
    cfg: DictConfig
    env_step: int
    fingerprint: str
    rng_before: dict


def eval_hooks(cfg: DictConfig) -> list[Callable[[EvalView], None]]:
    """The hooks the config asks for after each evaluation, located by name as Hydra locates an agent's class
    (`train.rerun_eval` calls `train.rerun_eval_hook`, the viewer's recorder): the loop imports no tool."""
    if not cfg.train.get("rerun_eval", False):
        return []
    return [hydra.utils.get_method(str(cfg.train.rerun_eval_hook))]


class Trainer:
    """One run: builds env, eval env, replay and agent from a validated config, then trains."""

    def __init__(self, cfg: DictConfig, on_eval: Callable[[int, float], None] | None = None):
        self.cfg = cfg
        self.on_eval = on_eval  # e.g. Optuna's trial.report + prune check; may raise to stop
        self.eval_hooks = eval_hooks(cfg)
        self.resolved = OmegaConf.to_container(cfg, resolve=True)
        self.fingerprint = config_fingerprint(self.resolved)
        self.record = RunRecord(cfg.run_dir)
        self.record.check_config(self.fingerprint)
        if self.record.finished():
            raise AlreadyFinished(str(self.record.dir))
        recorded_threads = run_threads(self.record.meta) if self.record.exists() else None  # a resume keeps them

        self.device = resolve_device(cfg.device)
        self.threads = compute_lib.resolve_threads(cfg.compute, recorded_threads)
        torch.set_num_threads(self.threads)  # before anything is computed
        # Adam moments of units with no gradient decay into denormal floats, which make CPU kernels
        # many times slower as a run goes on (GPUs flush them already); flushing them to zero is harmless.
        self.flush_denormal = torch.set_flush_denormal(True)
        retain_freed_memory()
        seed_everything(cfg.seed)
        pixels = cfg.agent.obs_type == "pixels"
        self.gl_backend = configure_gl(None if cfg.env.gl == "auto" else cfg.env.gl) if pixels else None
        self.env = DMCEnv(cfg.task, seed=cfg.seed, **env_kwargs(cfg))
        self.eval_env = DMCEnv(cfg.task, seed=cfg.seed + EVAL_SEED_OFFSET, **env_kwargs(cfg))  # separate RNG stream
        spec = self.env.spec

        replay_device = self.device if cfg.train.replay_device == "auto" else torch.device(cfg.train.replay_device)
        self.replay = FrameReplay(
            cfg.train.replay_capacity, spec.frame_shape, spec.frame_dtype, spec.action_shape,
            spec.frame_stack, device=replay_device, seed=cfg.seed,
        )
        faults.poison_replay_rewards(self.replay)  # only where the test-only failpoint replay.reward is set
        self.agent = validation.instantiate_agent(cfg, spec.obs_shape, spec.action_shape, self.device)
        recorded = self.record.meta.get("conv_compute") if self.record.exists() else None
        self.conv_compute, self.conv_compute_source = compute_lib.resolve(
            cfg.compute, next(iter(self.agent.conv_trunks()), None), cfg.agent.batch_size, self.device, recorded)
        self.agent.set_conv_compute(self.conv_compute)
        self.speed_levers = compute_lib.apply_levers(cfg.compute, self.agent, self.device)
        self.action_rng = np.random.default_rng(cfg.seed)  # warm-up actions
        self.env_step = 0
        self.agent_step = 0
        self.episode = 0
        self.episode_return = 0.0
        self.last_train_return = math.nan
        self.last_eval = math.nan
        self.last_eval_rng = None  # the eval env's RNG state before the last evaluation
        self.metrics = MetricWindow()
        self.wall_offset = 0.0  # wall time of earlier segments of a resumed run
        self.last_checkpoint_step = -1
        self.last_checkpoint_clock = self.episode_start_clock = time.monotonic()  # wall-time checkpoints' clocks
        self.board = tensorboard_sink.Board(self.record.dir, self.resolved, enabled=False)  # train() opens the real one

    # ---- evaluation ----------------------------------------------------------------------------
    def evaluate(self) -> list[float]:
        return evaluate_policy(self.agent, self.eval_env, self.cfg.train.eval_episodes)

    def _record_eval(self) -> None:
        self._check_finite()  # a policy made of NaN weights would only meet the physics' refusal
        rng_before = self.eval_env.rng_state()
        returns = self.evaluate()
        self.last_eval_rng = rng_before  # kept in checkpoints: the last evaluation's first episode can be replayed
        for hook in self.eval_hooks:  # e.g. train.rerun_eval: the first episode again, into <run_dir>/rerun/
            hook(EvalView(self.agent, self.eval_env, self.cfg, self.env_step, self.fingerprint, rng_before))
        self.last_eval = float(np.mean(returns))
        row = {
            "env_step": self.env_step, "agent_step": self.agent_step,
            "mean_return": f"{self.last_eval:.4f}", "std_return": f"{np.std(returns):.4f}",
            "episode_returns": ";".join(f"{r:.4f}" for r in returns),
            "wall_time_s": f"{self.wall_time():.1f}",
        }
        faults.hit("evaluation.row")  # make soak kills here: the evaluation played, its row not yet written
        self.record.log_eval(row)
        self.board.eval_row(row)
        if self.on_eval is not None:
            self.on_eval(self.env_step, self.last_eval)

    # ---- checkpoints ---------------------------------------------------------------------------
    def wall_time(self) -> float:
        return self.wall_offset + time.time() - self.t_start

    def checkpoint(self) -> None:
        self._check_finite()
        self.replay.save_new(self.record.replay_dir)
        self.record.save_checkpoint({
            "fingerprint": self.fingerprint,
            "agent": self.agent.state_dict(),
            "replay": self.replay.state_dict(),
            "counters": {
                "env_step": self.env_step, "agent_step": self.agent_step, "episode": self.episode,
                "last_eval": self.last_eval, "last_train_return": self.last_train_return,
                "wall_time": self.wall_time(),
            },
            "rng": global_rng_state(),
            "metric_window": self.metrics.state_dict(),
            "action_rng": self.action_rng.bit_generator.state,
            "env_rng": [e.rng_state() for e in (self.env, self.eval_env)],
            "last_eval_rng": self.last_eval_rng,
        })
        self.replay.prune_snapshots(self.record.replay_dir, self.replay.total)
        self.last_checkpoint_step = self.env_step
        self.last_checkpoint_clock = time.monotonic()
        self.board.flush()

    def restore(self) -> bool:
        if not self.record.checkpoint_path.exists():
            return False
        state = self.record.load_checkpoint(self.fingerprint, map_location=self.device)
        self.agent.load_state_dict(state["agent"])
        self.replay.load_snapshots(self.record.replay_dir, state["replay"])
        c = state["counters"]
        self.env_step, self.agent_step, self.episode = c["env_step"], c["agent_step"], c["episode"]
        self.last_eval, self.last_train_return = c["last_eval"], c["last_train_return"]
        self.wall_offset = c["wall_time"]
        set_global_rng_state(state["rng"])
        self.metrics.load_state_dict(state["metric_window"], self.device)
        self.action_rng.bit_generator.state = state["action_rng"]
        for env, s in zip((self.env, self.eval_env), state["env_rng"]):
            env.set_rng_state(s)
        self.last_eval_rng = state.get("last_eval_rng")  # None in a checkpoint of an earlier suite
        self.record.rewind_to(state["records"])  # rows written after the checkpoint are recomputed
        self.last_checkpoint_step = self.env_step
        return True

    def _check_finite(self, means: dict[str, float] | None = None, action: np.ndarray | None = None) -> None:
        """A non-finite loss (any update since the last row: NaN and inf survive the sums) fails the run, named;
        so does a non-finite action (the loss that made the weights so is named when the window holds it)."""
        found = [(n, v) for n, v in (self.metrics.means(reset=False) if means is None else means).items()
                 if not math.isfinite(v)]
        if not found and action is not None and not np.isfinite(action).all():
            found = [("action", float(action[~np.isfinite(action)][0]))]
        for name, v in found[:1]:
            self.record.fail({"env_step": self.env_step, "update": self.agent.num_updates, "loss": name, "value": v,
                              "last_good_checkpoint_env_step": self.last_checkpoint_step})
            raise RunFailed(f"non-finite {name}={v} at env_step {self.env_step} (update {self.agent.num_updates}); "
                            f"last good checkpoint (env step {self.last_checkpoint_step}) kept")

    # ---- training ------------------------------------------------------------------------------
    def train(self, resumed: bool | None = None) -> RunRecord:
        """Train to the budget; `resumed`: whether restore() already loaded the checkpoint (None: do it now)."""
        if resumed is None:
            resumed = self.restore()
        interrupts.check()  # a signal while the process started: nothing written yet
        identity, process, settings = self._identity(), base_meta(self.device), self._launch_settings()
        if not resumed:
            self.record.start(OmegaConf.to_yaml(self.resolved), identity)
        self.record.begin_segment(self.env_step, resumed, process, settings)
        self._open_board()
        self.t_start = time.time()
        self.last_checkpoint_clock = time.monotonic()  # a resumed run's wall-time interval counts from its launch
        if not resumed:
            if self.cfg.train.eval_at_start:
                self._record_eval()
            self.checkpoint()  # a run always has a checkpoint to resume from
        self._step_loop()
        self._finish()
        return self.record

    # ---- what the record is told of a run, and of each launch of it ----------------------------
    def _identity(self) -> dict:
        """What the run is (meta.json's first fields)."""
        cfg = self.cfg
        return {"task": cfg.task, "agent": cfg.agent.name,
                "method": method_label(cfg.agent.name, cfg.ablation, cfg.compute.precision),
                "ablation": cfg.ablation, "seed": cfg.seed, "env_steps": cfg.env_steps,
                "action_repeat": cfg.action_repeat, "batch_size": cfg.agent.batch_size,
                "config_fingerprint": self.fingerprint}

    def _launch_settings(self) -> dict:
        """How this launch computes: what a result may depend on beyond the config."""
        return {"gl_backend": self.gl_backend, "gl_renderer": self._gl_renderer(), "shadow_size": self.env.shadow_size,
                "flush_denormal": self.flush_denormal, "threads": self.threads,
                "conv_compute": asdict(self.conv_compute), "conv_compute_source": self.conv_compute_source,
                "speed_levers": self.speed_levers, "replay_bytes": self.replay.nbytes}

    def _open_board(self) -> None:
        """TensorBoard events rebuilt from the CSVs as the checkpoint left them, then written live; W&B fed the
        same rows."""
        self.board = tensorboard_sink.rebuild(self.record.dir, self.resolved,
                                              enabled=bool(self.cfg.train.get("tensorboard", True)),
                                              say=lambda note: print(note, file=sys.stderr))
        self.board = wandb_sink.beside(self.board, self.record.dir, self.resolved)

    # ---- the step loop -------------------------------------------------------------------------
    def _step_loop(self) -> None:
        """Agent steps to the budget: evaluations on the grid of env steps, checkpoints and stops at episode ends."""
        cfg, tc = self.cfg, self.cfg.train
        obs = self._begin_episode()
        bar = _progress(cfg, initial=self.env_step)
        self._speed_from = (time.time(), self.env_step)  # train.csv's steps_per_s: this launch's pace
        while self.env_step < cfg.env_steps:
            interrupts.check()  # the safe point of training: between env steps, no write under way
            action = self._agent_step(obs)
            obs, done = self._env_step(action)
            bar.update(cfg.action_repeat)
            if self.env_step % tc.eval_every_env_steps == 0:
                self._record_eval()
                bar.set_postfix(eval=f"{self.last_eval:.1f}", ep_return=f"{self.last_train_return:.1f}")
            if done:
                self._end_episode()
                if self.env_step < cfg.env_steps:
                    obs = self._begin_episode()
        bar.close()

    def _begin_episode(self) -> np.ndarray:
        obs = self.env.reset()
        self.episode_start_clock = time.monotonic()
        self.replay.add_first(self.env.last_frame)
        self.episode_return = 0.0
        return obs

    def _agent_step(self, obs: np.ndarray) -> np.ndarray:
        """The action for `obs` (uniform during warm-up, then the agent's) and, after warm-up, the agent's update:
        a train.csv row each time its update count reaches a multiple of train.log_every_updates."""
        if self.agent_step < self.cfg.train.warmup_agent_steps:
            return self.action_rng.uniform(-1.0, 1.0, self.env.spec.action_shape).astype(np.float32)
        action = self.agent.act(obs, eval_mode=False, env_step=self.env_step)
        if not np.isfinite(action).all():  # NaN weights: fail naming the loss before the physics refuses it
            self._check_finite(action=action)
        updates = self.agent.num_updates
        self.metrics.add(self.agent.update(self.replay, self.env_step))
        # an agent may skip a call (DrQ-v2 updates every 2nd agent step): a row per update count reached
        if self.agent.num_updates != updates and self.agent.num_updates % self.cfg.train.log_every_updates == 0:
            started, from_step = self._speed_from
            self._log_train((self.env_step - from_step) / max(time.time() - started, 1e-9))
        return action

    def _log_train(self, steps_per_s: float) -> None:
        means = self.metrics.means()
        self._check_finite(means)
        row = {"env_step": self.env_step, "agent_step": self.agent_step, "update": self.agent.num_updates,
               "episode": self.episode, "episode_return": self.last_train_return, "steps_per_s": round(steps_per_s, 2)}
        row.update(means)  # the means over the updates since the previous row
        self.record.log_train(row)
        self.board.train_row(row)

    def _env_step(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """`action` in the environment, its transition into the replay; the next observation and whether the
        episode ended."""
        obs, reward, done, discount = self.env.step(action)
        self.replay.add(action, reward, discount, self.env.last_frame)
        self.episode_return += reward
        self.env_step += self.cfg.action_repeat
        self.agent_step += 1
        return obs, done

    def _end_episode(self) -> None:
        """The episode's return kept; a checkpoint when one is due or the budget is reached, then a stop if asked."""
        self.episode += 1
        self.last_train_return = self.episode_return
        # Checkpoints land on episode ends: the env needs only its RNG state to resume.
        now = time.monotonic()
        checkpoint_due = (self.env_step - self.last_checkpoint_step >= self.cfg.train.checkpoint_every_env_steps
                          or wall_checkpoint_due(now - self.last_checkpoint_clock, now - self.episode_start_clock,
                                                 self.cfg.train.get("checkpoint_every_minutes")))
        if checkpoint_due or self.env_step >= self.cfg.env_steps:
            self.checkpoint()
        self._stop_if_asked()

    def _stop_if_asked(self) -> None:
        """<run_dir>/STOP (campaign-stop) before the budget: checkpoint here, remove the file, raise RunStopped."""
        if not self.record.stop_asked() or self.env_step >= self.cfg.env_steps:
            return
        if self.last_checkpoint_step != self.env_step:
            self.checkpoint()
        self.record.clear_stop()
        raise RunStopped(f"stopped as asked at env step {self.env_step}, checkpointed: run the same command to resume")

    # ---- finishing -----------------------------------------------------------------------------
    def _finish(self) -> None:
        """The last checkpoint (unless the last episode end wrote it), meta.json's final fields, the board closed."""
        if self.last_checkpoint_step != self.env_step:
            self.checkpoint()
        self.record.finish(self.wall_time(), self.last_eval)
        self.board.close()

    def _gl_renderer(self) -> str | None:
        if self.gl_backend is None:
            return None
        self.env.render()
        return gl_renderer_string(self.env.physics)


def wall_checkpoint_due(since_checkpoint_s: float, episode_s: float, every_minutes: float | None) -> bool:
    """Whether an episode end is the last before `every_minutes` of wall time pass since the last checkpoint, the
    next episode taken to last as long as the one that just ended (an evaluation inside it runs over): a run that
    ends without warning then loses about that interval at most, not the env-step interval's hours."""
    return every_minutes is not None and since_checkpoint_s + episode_s >= 60.0 * every_minutes


def _progress(cfg, initial: int):
    return tqdm(total=cfg.env_steps, initial=initial, unit="env step", unit_scale=True, dynamic_ncols=True,
                disable=not cfg.train.progress, mininterval=0.5 if sys.stderr.isatty() else 30.0,
                desc=f"{cfg.agent.name} {cfg.task} s{cfg.seed}", file=sys.stderr)


def run(cfg: DictConfig, on_eval=None) -> RunRecord:
    """Validate, build, train; a failure after start is recorded in meta.json. A SIGTERM or SIGINT deferred
    (ccfdm.harness.interrupts) ends it as "interrupted" at the loop's next safe point.

    Bad input (a field, the run dir, a checkpoint that does not fit or does not load) raises ConfigError
    before anything trains and leaves the run dir as it was; a fault during training keeps its traceback."""
    try:
        notes = validation.validate(cfg)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    for note in notes:
        print(note, file=sys.stderr)
    try:
        trainer = Trainer(cfg, on_eval=on_eval)
        resumed = trainer.restore()
    except AlreadyFinished as done:
        print(f"run already finished, nothing to do: {done}", file=sys.stderr)
        return RunRecord(str(done))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    try:
        return trainer.train(resumed=resumed)
    except RunFailed:
        raise
    except BaseException as exc:
        trainer.board.close()  # what it holds past the checkpoint is rebuilt from the CSVs on resume
        _record_unfinished(trainer, exc)
        one_line = _unfinished_error(trainer, exc)
        if one_line is not None:
            raise one_line from None
        raise


def _out_of_space(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS


def _record_unfinished(trainer: Trainer, exc: BaseException) -> None:
    """The record of a running run that `exc` ended: "interrupted" (a signal, a stop asked for, a full disk), "pruned"
    (RunPruned) or "failed", with the error and the last good checkpoint."""
    failure = {"env_step": trainer.env_step, "error": f"{type(exc).__name__}: {exc}",
               "last_good_checkpoint_env_step": trainer.last_checkpoint_step}
    stopped = isinstance(exc, (KeyboardInterrupt, SystemExit, RunStopped)) or _out_of_space(exc)
    end = trainer.record.prune if isinstance(exc, RunPruned) else trainer.record.interrupt if stopped else \
        trainer.record.fail
    with contextlib.suppress(OSError):  # no room for meta.json either: it keeps its last state (atomic writes)
        end(failure)


def _unfinished_error(trainer: Trainer, exc: BaseException) -> Exception | None:
    """The one line a full disk (RunOutOfSpace) or a signal (RunInterrupted) ends the run with, saying how to resume;
    None for any other error, which keeps its traceback."""
    resume = (f"the checkpoint at env step {trainer.last_checkpoint_step} is kept: run the same command to "
              "resume" if trainer.last_checkpoint_step >= 0 else "no checkpoint yet: the same command starts it")
    if _out_of_space(exc):
        return RunOutOfSpace(f"{exc.filename or trainer.record.dir}: no space left on the device at env step "
                             f"{trainer.env_step}; {resume} once space is freed")
    if isinstance(exc, KeyboardInterrupt):  # Ctrl-C, or SIGTERM as ccfdm.train turns it into one
        cause = str(exc) or "SIGINT"
        return RunInterrupted(f"interrupted by {cause} at env step {trainer.env_step}; {resume}")
    return None
