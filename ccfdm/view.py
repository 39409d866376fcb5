"""Rerun recordings of evaluation rollouts: what the agent saw and what it (and CCFDM) made of it.

    python -m ccfdm.view <run_dir> [--checkpoint PATH] [--episodes N] [--max-steps N] [--name NAME]
                         [--spawn | --serve] [--device auto|cpu|cuda]
    make view RUN=<run_dir> [CHECKPOINT=...] [EPISODES=n]

Loads `<run_dir>/config.yaml` (the resolved config) and a checkpoint (default
`<run_dir>/checkpoints/latest.pt`), rebuilds the agent and an environment with a seed of its own
(not the training or evaluation seed), plays deterministic evaluation episodes and writes
`<run_dir>/rerun/<name>.rrd` (default name `eval-<checkpoint env_step>`; an existing file is never
overwritten: a suffix -1, -2, ... is added). Open it later with the viewer of the same version:
`.venv/bin/rerun <file>.rrd`. `--spawn` then opens the native viewer on it (needs a display),
`--serve` hosts the web viewer on 127.0.0.1 until Ctrl-C. `RERUN=off` disables all logging: the
command says so and exits 0 without writing anything.

Timelines: `env_step` (env steps = agent steps x action repeat, counted from 0 within this viewing
session, continuing across episodes) and `episode`. Each row at env_step t describes the
transition that starts there: the frames of o_t, the action a_t, Q1/Q2(o_t, a_t), the policy's
entropy at o_t, the reward r_t of a_t, the return after it, and for CCFDM agents the FDM error of
(o_t, a_t, o_{t+1}), the intrinsic reward it implies at the checkpoint's training env_step, and
sim(q', k'+). The episode's last frame is logged alone at its final env_step.

Entity paths:
    frames/render           the newest rendered frame, render_size x render_size (HWC RGB)
    frames/crop             the newest frame of the centre-cropped stack the networks see (agents that crop)
    policy/action/<i>       each action dimension
    policy/entropy          0.5 |A| (1 + log 2 pi) + sum log_std (the pre-tanh Gaussian: nets.gaussian_entropy;
                            a policy with one: drqv2's exploration stddev follows a schedule)
    critic/q1, critic/q2    Q of the chosen action
    reward/extrinsic        the env reward summed over the action repeat
    reward/return           the extrinsic return so far in the episode
    ccfdm/fdm_error, ccfdm/intrinsic_reward, ccfdm/positive_similarity   (agents with transition_diagnostics)
    episodes                a text log line per finished episode
    run                     a static text document describing the run and checkpoint

The checkpoint's facts (training env_step, agent, task, fingerprint, C, decay) are also recording
properties (`__properties/checkpoint`).

Bad input (no run directory / config / checkpoint, a checkpoint of another agent or config,
rerun-sdk missing) prints one line saying what is wrong and how to fix it and exits with code 2.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import torch

from ccfdm.harness import validation
from ccfdm.harness.benchmark import EVAL_SEED_OFFSET
from ccfdm.harness.checkpoints import RunLoadError, load_run, run_like_training
from ccfdm.harness.envs import DMCEnv, configure_gl, env_kwargs
from ccfdm.harness.perturb import SETTINGS, Perturber, episode_rng
from ccfdm.harness.provenance import git_state
from ccfdm.harness.recordings import FINAL_PROPERTY, REPLAYED_EPISODE
from ccfdm.harness.run_record import EVAL_NAME, FINAL_AGENT_NAME, FINAL_RECORDING, RERUN_DIR, RunRecord, read_rows
from ccfdm.harness.runtime import resolve_device

RERUN_PIN = "rerun-sdk==0.41.*"
APPLICATION_ID = "ccfdm"
VIEW_SEED_OFFSET = 2_000_000  # training env: seed, evaluation env: seed + EVAL_SEED_OFFSET


class ViewError(RunLoadError):
    """Bad input: reported as one message, exit code 2."""


# ---- rerun ---------------------------------------------------------------------------------------
def rerun_disabled() -> bool:
    """RERUN=off (or 0/false), the SDK's own switch."""
    return os.environ.get("RERUN", "").strip().lower() in ("off", "0", "false")


def import_rerun():
    try:
        import rerun as rr
        import rerun.blueprint
    except ImportError as exc:
        raise ViewError(
            f"rerun-sdk is not installed ({exc}); install it with `make install` or "
            f"`.venv/bin/pip install '{RERUN_PIN}'`"
        ) from None
    return rr


def blueprint_for(rr, agent, env):
    """The blueprint of a recording of `agent` in `env`: its FDM panels, its crop, its action dimensions."""
    return blueprint(rr, has_fdm_diagnostics(agent), env.obs_type == "pixels" and agent.crops,
                     int(np.prod(env.spec.action_shape)))


def blueprint(rr, ccfdm: bool, crop: bool, action_dim: int):
    """Images on top (rendered frame, network crop, run info), scalar series below."""
    rrb = rr.blueprint
    images = [rrb.Spatial2DView(origin="frames/render", name="rendered frame")]
    if crop:
        images.append(rrb.Spatial2DView(origin="frames/crop", name="network input (centre crop)"))
    images.append(rrb.TextDocumentView(origin="run", name="run"))
    series = [
        rrb.TimeSeriesView(origin="policy/action", name=f"action ({action_dim} dims)"),
        rrb.TimeSeriesView(origin="reward/extrinsic", name="extrinsic reward"),
        rrb.TimeSeriesView(origin="reward/return", name="return so far"),
        rrb.TimeSeriesView(origin="critic", name="Q1 / Q2 of the action"),
        rrb.TimeSeriesView(origin="policy/entropy", name="policy entropy"),
    ]
    if ccfdm:
        series += [
            rrb.TimeSeriesView(origin="ccfdm/fdm_error", name="FDM prediction error"),
            rrb.TimeSeriesView(origin="ccfdm/intrinsic_reward", name="intrinsic reward"),
            rrb.TimeSeriesView(origin="ccfdm/positive_similarity", name="sim(q', k'+)"),
        ]
    series.append(rrb.TextLogView(origin="episodes", name="episodes"))
    layout = rrb.Vertical(
        rrb.Horizontal(*images, column_shares=[2] * (len(images) - 1) + [1]),
        rrb.Grid(*series, grid_columns=3 if len(series) <= 6 else 4),
        row_shares=[2, 3],
    )
    return rrb.Blueprint(layout, rrb.TimePanel(timeline="env_step"), collapse_panels=True)


def unique_path(directory: Path, name: str) -> Path:
    """<directory>/<name>.rrd, or <name>-1.rrd, <name>-2.rrd, ... if taken (never overwrites)."""
    path = directory / f"{name}.rrd"
    i = 0
    while path.exists() or path.with_name(path.name + ".part").exists():
        i += 1
        path = directory / f"{name}-{i}.rrd"
    return path


class Recording:
    """A RecordingStream whose only sink is a file: written to <path>.part, renamed on close."""

    def __init__(self, rr, path: Path, name: str, default_blueprint):
        self.rr, self.path = rr, path
        self.part = path.with_name(path.name + ".part")
        path.parent.mkdir(parents=True, exist_ok=True)
        # Larger chunks than the default 200 ms tick: a step takes ~50-200 ms on a CPU, so the default
        # would write one chunk per entity per step (a few KiB of overhead each).
        batcher = rr.ChunkBatcherConfig(flush_tick=2.0, flush_num_bytes=8 << 20)
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()), batcher_config=batcher)
        self.stream.save(self.part, default_blueprint=default_blueprint)  # the sink, before anything is logged
        self.stream.send_recording_name(name)

    def close(self, keep: bool = True) -> Path | None:
        self.stream.flush()
        self.stream.disconnect()  # closes the file sink (writes the footer)
        if keep:
            os.replace(self.part, self.path)
            return self.path
        self.part.unlink(missing_ok=True)
        return None


# ---- rollouts --------------------------------------------------------------------------------------
def has_fdm_diagnostics(agent) -> bool:
    """Whether the agent has a forward model whose per-transition error the viewer can log (CCFDM with its FDM)."""
    return callable(getattr(agent, "transition_diagnostics", None)) and getattr(agent, "has_fdm", False)


class RolloutRecorder:
    """Plays deterministic episodes of `agent` in `env` and logs them to a RecordingStream."""

    def __init__(self, rr, stream, agent, env, train_env_step: int, jpeg_quality: int | None = None):
        self.rr, self.stream, self.agent, self.env = rr, stream, agent, env
        self.train_env_step = int(train_env_step)
        self.jpeg_quality = jpeg_quality  # None: frames as they are (lossless)
        self.pixels = env.obs_type == "pixels"
        self.crop = self.pixels and getattr(agent, "crops", False)
        self.ccfdm = has_fdm_diagnostics(agent)
        self.env_step = 0  # within this viewing session
        self.returns: list[float] = []

    def _scalar(self, path: str, value: float) -> None:
        self.stream.log(path, self.rr.Scalars(float(value)))

    def _frames(self, obs) -> None:
        frame = self.env.last_frame if self.pixels else self.env.render()
        if self.pixels:
            frame = frame.transpose(1, 2, 0)
        self.stream.log("frames/render", self._image(frame))
        if self.crop:
            x = self.agent.net_input(torch.as_tensor(obs).unsqueeze(0))[0, -3:]
            self.stream.log("frames/crop", self._image(x.permute(1, 2, 0).cpu().numpy()))

    def _image(self, hwc: np.ndarray):
        image = self.rr.Image(np.ascontiguousarray(hwc))
        return image if self.jpeg_quality is None else image.compress(jpeg_quality=self.jpeg_quality)

    def _act(self, obs):
        """The deterministic action (agent.act(obs, eval_mode=True)), Q1/Q2 of it, the entropy (None for a
        policy without one)."""
        values = self.agent.inspect(obs)
        return self.agent.act(obs, eval_mode=True), values["q1"], values["q2"], values.get("entropy")

    def _set_time(self, episode: int) -> None:
        self.stream.set_time("env_step", sequence=self.env_step)
        self.stream.set_time("episode", sequence=episode)

    def play(self, episode: int, max_steps: int | None = None) -> float:
        """One episode (or its first `max_steps` agent steps); returns its extrinsic return."""
        env, total, steps, done = self.env, 0.0, 0, False
        obs = env.reset()
        while not done and (max_steps is None or steps < max_steps):
            self._set_time(episode)
            self._frames(obs)
            action, q1, q2, entropy = self._act(obs)
            next_obs, reward, done, _ = env.step(action)
            total += reward
            for i, a in enumerate(np.atleast_1d(action)):
                self._scalar(f"policy/action/{i}", a)
            if entropy is not None:
                self._scalar("policy/entropy", entropy)
            self._scalar("critic/q1", q1)
            self._scalar("critic/q2", q2)
            self._scalar("reward/extrinsic", reward)
            self._scalar("reward/return", total)
            if self.ccfdm:
                d = self.agent.transition_diagnostics(obs, action, next_obs, self.train_env_step)
                for key in ("fdm_error", "intrinsic_reward", "positive_similarity"):
                    self._scalar(f"ccfdm/{key}", d[key])
            obs = next_obs
            steps += 1
            self.env_step += env.action_repeat
        self._set_time(episode)
        self._frames(obs)  # the last observation
        status = "ended" if done else f"stopped after {steps} agent steps"
        self.stream.log("episodes", self.rr.TextLog(f"episode {episode}: return {total:.2f} ({status})"))
        self.returns.append(total)
        return total


def describe(rr, stream, *, cfg, train_env_step: int, checkpoint: str, fingerprint: str | None, agent,
             view_seed: int) -> None:
    """The run facts: a static text document and the recording's properties."""
    ccfdm = has_fdm_diagnostics(agent)
    facts = {
        "agent": str(cfg.agent.name), "task": str(cfg.task), "train_seed": int(cfg.seed), "view_seed": int(view_seed),
        "train_env_step": int(train_env_step), "action_repeat": int(cfg.action_repeat),
        "render_size": int(cfg.agent.get("render_size", 0) or 0), "crop_size": int(cfg.agent.get("crop_size", 0) or 0),
        "checkpoint": str(checkpoint), "fingerprint": str(fingerprint),
    }
    lines = [f"# {facts['agent']} on {facts['task']} (seed {facts['train_seed']})", "",
             f"- checkpoint: `{checkpoint}` at training env step **{train_env_step}**",
             f"- viewing env seed {view_seed}, action repeat {facts['action_repeat']}, deterministic policy "
             f"(centre crop {facts['crop_size']} of {facts['render_size']})",
             "- timelines: `env_step` (this session), `episode`"]
    if ccfdm:
        C, gamma = float(agent.intrinsic_weight), float(agent.intrinsic_decay)
        facts.update(intrinsic_weight=C, intrinsic_decay=gamma,
                     intrinsic_scale=C * math.exp(-gamma * train_env_step))
        lines.append(f"- curiosity: C = {C:g}, decay = {gamma:g}, C e^(-decay t) = "
                     f"{facts['intrinsic_scale']:.4g} at t = {train_env_step}")
    stream.log("run", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
    stream.send_property("checkpoint", rr.AnyValues(**facts))


# ---- loading a run ---------------------------------------------------------------------------------
def configure_frames(cfg) -> None:
    """Headless GL as the run's config asks, for every agent (a state agent's frames are rendered for the view)."""
    try:
        configure_gl(None if cfg.env.get("gl", "auto") == "auto" else cfg.env.gl)
    except RuntimeError as exc:  # no headless GL: the message says what to install
        raise ViewError(str(exc)) from None


def trained_agent(cfg, state: dict, run_dir: Path, env: DMCEnv, device):
    """The run's agent with the checkpoint's networks, computing as the run did (run_like_training)."""
    agent = validation.instantiate_agent(cfg, env.spec.obs_shape, env.spec.action_shape, device)
    agent.load_state_dict(state["agent"])
    run_like_training(agent, run_dir)
    return agent


# ---- the command -------------------------------------------------------------------------------------
def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_cli() -> list[str]:
    exe = Path(sys.executable).with_name("rerun")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "rerun"]


def serve_command(path: Path, web_port: int, grpc_port: int) -> list[str]:
    return rerun_cli() + ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port),
                          "--port", str(grpc_port), str(path)]


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m ccfdm.view", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--checkpoint", type=Path, default=None, help="default: <run_dir>/checkpoints/latest.pt")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--max-steps", type=int, default=None,
                   help="agent steps per episode at most (default: the whole episode)")
    p.add_argument("--name", default=None, help="recording name: <run_dir>/rerun/<name>.rrd (default eval-<env_step>)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda[:n]")
    p.add_argument("--seed", type=int, default=None,
                   help=f"viewing env seed (default: training seed + {VIEW_SEED_OFFSET})")
    p.add_argument("--setting", default="clean", help="a visual perturbation of ccfdm.generalize (e.g. color_hard): "
                   "what the agent sees under it")
    p.add_argument("--final", action="store_true", help="a finished run's final agent (final_agent.pt): the first "
                   "episode of its last evaluation, frames JPEG-compressed, into <run_dir>/rerun/final.rrd")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--spawn", action="store_true", help="open the native viewer on the file (needs a display)")
    mode.add_argument("--serve", action="store_true", help="host the web viewer on 127.0.0.1 until Ctrl-C")
    p.add_argument("--web-port", type=int, default=9090)
    p.add_argument("--grpc-port", type=int, default=9876)
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    if args.max_steps is not None and args.max_steps < 1:
        p.error("--max-steps must be >= 1")

    if args.setting not in SETTINGS:
        p.error(f"--setting {args.setting!r}: not one of {', '.join(SETTINGS)}")
    if args.final:
        given = [flag for flag, value in (("--checkpoint", args.checkpoint), ("--name", args.name),
                                          ("--seed", args.seed), ("--max-steps", args.max_steps),
                                          ("--episodes", args.episodes != 1), ("--setting", args.setting != "clean"))
                 if value]
        if given:
            p.error(f"--final plays the final agent's one episode as it was evaluated; {given[0]} does not apply")
    name = args.name
    if name is not None and (not name or "/" in name or os.sep in name or name.startswith(".")):
        p.error(f"--name {args.name!r}: a plain file name without directories")
    return args


def view(args) -> Path | None:
    if args.spawn and not has_display():
        raise ViewError("--spawn needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set); without --spawn the "
                        "recording is saved to a file: open it where a display exists with `rerun <file>.rrd`, "
                        "or use --serve")
    cfg, state, ckpt, train_env_step = load_run(args.run_dir, args.checkpoint)
    if rerun_disabled():
        print("RERUN=off: Rerun logging is disabled, nothing recorded (unset RERUN to record)", file=sys.stderr)
        return None
    rr = import_rerun()
    configure_frames(cfg)
    seed = int(cfg.seed) + VIEW_SEED_OFFSET if args.seed is None else args.seed
    env = DMCEnv(cfg.task, seed=seed, **env_kwargs(cfg))
    agent = trained_agent(cfg, state, args.run_dir, env, resolve_device(args.device))

    name = args.name or f"eval-{train_env_step}" + ("" if args.setting == "clean" else f"-{args.setting}")
    path = unique_path(args.run_dir / "rerun", name)
    rec = Recording(rr, path, path.stem, blueprint_for(rr, agent, env))
    recorder = RolloutRecorder(rr, rec.stream, agent, env, train_env_step)
    interrupted = False
    try:
        describe(rr, rec.stream, cfg=cfg, train_env_step=train_env_step, checkpoint=ckpt,
                 fingerprint=state.get("fingerprint"), agent=agent, view_seed=seed)

        env.render()  # GL contexts exist before a texture upload
        perturber = Perturber(env.physics, int(cfg.env.camera_id))
        for ep in range(args.episodes):
            perturber.apply(SETTINGS[args.setting], episode_rng(args.setting, ep))
            ret = recorder.play(ep, args.max_steps)
            print(f"episode {ep}: return {ret:.2f}", file=sys.stderr)
    except KeyboardInterrupt:
        interrupted = True  # keep what was recorded: it is a valid recording
    except BaseException:
        rec.close(keep=False)
        raise
    rec.close()
    print(f"{'interrupted; ' if interrupted else ''}recorded {len(recorder.returns)} episode(s), "
          f"{recorder.env_step} env steps: {path}", file=sys.stderr)
    print(f"view it with: {' '.join(rerun_cli())} {path}", file=sys.stderr)
    if interrupted:
        return path
    if args.spawn:
        subprocess.Popen(rerun_cli() + [str(path)], start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    elif args.serve:
        print(f"serving on http://127.0.0.1:{args.web_port} (Ctrl-C stops it)", file=sys.stderr)
        serve(serve_command(path, args.web_port, args.grpc_port))
    return path


def serve(cmd: list[str]) -> None:
    """Runs the web viewer's server `cmd` until it ends, Ctrl-C or a SIGTERM of this process. The server runs in a
    process group of its own (the `rerun` command starts the viewer binary as its child), which is stopped with
    this process: SIGTERM, then SIGKILL after 10 s, so nothing of it outlives this process holding the ports."""
    def stop(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    server = None
    previous = signal.signal(signal.SIGTERM, stop)
    try:
        server = subprocess.Popen(cmd, process_group=0)
        server.wait()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        if server is not None:
            stop_group(server)


def stop_group(process: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM to the process group that `process` leads, SIGKILL to what is left of it after `grace_s`."""
    import psutil

    try:
        members = [psutil.Process(process.pid), *psutil.Process(process.pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        members = []
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:  # nothing left in the group
            break
        _, alive = psutil.wait_procs(members, timeout=grace_s)
        if not alive:
            break
    process.wait()


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        path = record_final(args.run_dir, args.device) if args.final else view(args)
    except RunLoadError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if path is not None:
        print(path)
    return 0


# ---- a finished run's final agent (the campaign records it for results/runs) ------------------------------
FINAL_JPEG_QUALITY = 80  # a reacher_easy episode's frames (251 renders and crops) stay well under the size bound


def record_final(run_dir: Path, device: str = "cpu") -> Path | None:
    """<run_dir>/rerun/final.rrd: one deterministic episode of a finished run's final agent (final_agent.pt), as
    `make view` records it, its frames JPEG-compressed so that the committed record stays small. The episode is
    the first of the run's last evaluation, replayed from the eval env's RNG state that final_agent.pt kept (its
    return is then the first of eval.csv's last row); networks saved without that state play an episode of the
    viewing seed instead. The recording's `final` properties say which, and give its provenance
    (ccfdm.harness.recordings reads them back). An existing final.rrd is never overwritten."""
    run_dir = Path(run_dir)
    path = run_dir / FINAL_RECORDING
    if path.exists():
        raise ViewError(f"{path} exists and is never overwritten: move it aside to record it again")
    meta = RunRecord(run_dir).meta
    if meta.get("status") != "finished":
        raise ViewError(f"{run_dir}: status {meta.get('status')!r}; --final records a finished run's final agent")
    cfg, state, _, train_env_step = load_run(run_dir, run_dir / FINAL_AGENT_NAME)
    if rerun_disabled():
        print("RERUN=off: Rerun logging is disabled, nothing recorded (unset RERUN to record)", file=sys.stderr)
        return None
    rr = import_rerun()
    configure_frames(cfg)
    replay_rng = state.get("last_eval_rng")
    seed = int(cfg.seed) + (VIEW_SEED_OFFSET if replay_rng is None else EVAL_SEED_OFFSET)
    env = DMCEnv(cfg.task, seed=seed, **env_kwargs(cfg))
    if replay_rng is not None:
        env.set_rng_state(replay_rng)
    agent = trained_agent(cfg, state, run_dir, env, resolve_device(device))
    last = read_rows(run_dir / EVAL_NAME)[-1]
    rec = Recording(rr, path, "final", blueprint_for(rr, agent, env))
    try:
        describe(rr, rec.stream, cfg=cfg, train_env_step=train_env_step, checkpoint=FINAL_AGENT_NAME,
                 fingerprint=state.get("fingerprint"), agent=agent, view_seed=seed)
        episode_return = RolloutRecorder(rr, rec.stream, agent, env, train_env_step, FINAL_JPEG_QUALITY).play(0)
        rec.stream.send_property(FINAL_PROPERTY, rr.AnyValues(**final_facts(
            meta, train_env_step, episode_return, last,
            episode=REPLAYED_EPISODE if replay_rng is not None else f"viewing seed {seed}")))
    except BaseException:
        rec.close(keep=False)
        raise
    return rec.close()


def final_facts(meta: dict, checkpoint_env_step: int, episode_return: float, last_eval: dict, episode: str) -> dict:
    """The provenance of a final recording: the commit it was recorded at, the commits the run trained under, the
    networks' env step, which episode it plays, its return, and the run's last evaluation beside it."""
    here = git_state()
    return {"recorded_at_commit": str(here["commit"]), "recorded_dirty": bool(here["dirty"]),
            "trained_under": ",".join(dict.fromkeys(str(s.get("commit")) for s in meta.get("segments") or [])),
            "checkpoint_env_step": int(checkpoint_env_step), "episode": episode,
            "episode_return": float(episode_return), "last_eval_env_step": int(float(last_eval["env_step"])),
            "last_eval_mean_return": float(last_eval["mean_return"]),
            "last_eval_first_return": float(last_eval["episode_returns"].split(";")[0])}


# ---- during training (train.rerun_eval) --------------------------------------------------------------
def record_training_eval(view) -> Path | None:
    """The training loop's evaluation hook of `train.rerun_eval` (`view`: ccfdm.harness.loop.EvalView): replays
    the first episode of the evaluation that just ran (the eval env's RNG state from before it) into
    <run_dir>/rerun/train-eval-<env_step>.rrd. The eval env's RNG is restored afterwards, so the run computes
    exactly what it computes with the setting off. Deterministic policy: the replayed episode is the evaluated
    one. Never fails the run: a problem is printed and skipped."""
    if rerun_disabled():
        return None
    try:
        rr = import_rerun()
    except RunLoadError as err:
        print(f"train.rerun_eval: {err}; skipped", file=sys.stderr)
        return None
    env, agent, cfg, env_step = view.eval_env, view.agent, view.cfg, view.env_step
    after = env.rng_state()
    path = unique_path(Path(cfg.run_dir) / RERUN_DIR, f"train-eval-{env_step}")
    rec = Recording(rr, path, path.stem, blueprint_for(rr, agent, env))
    try:
        env.set_rng_state(view.rng_before)
        describe(rr, rec.stream, cfg=cfg, train_env_step=env_step, checkpoint="(training, live)",
                 fingerprint=view.fingerprint, agent=agent, view_seed=int(cfg.seed) + EVAL_SEED_OFFSET)
        RolloutRecorder(rr, rec.stream, agent, env, env_step).play(0)
    except Exception as exc:
        rec.close(keep=False)
        print(f"train.rerun_eval: recording failed ({type(exc).__name__}: {exc}); skipped", file=sys.stderr)
        return None
    finally:
        env.set_rng_state(after)
    return rec.close()


if __name__ == "__main__":
    sys.exit(main())
