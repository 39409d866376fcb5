"""Generalization under visual change: `python -m ccfdm.generalize <run_dir>` (make generalize RUN=...).

Plays a run's checkpoint in deterministic evaluation episodes (centre crop, tanh of the mean, extrinsic
return) on the evaluation environment's seeds, once per setting of a fixed, versioned suite of
perturbations of what the camera sees; the physics is never touched (only rendering fields of the model:
material, geom and texture colours, the camera's pose, the lights). Every draw comes from a generator
seeded by (suite version, setting, episode), so every number repeats. These settings are this suite's own,
not DMControl-GB's (whose colours and videos differ): the numbers are not comparable with its tables.

    clean          no change: the suite's standard evaluation of the checkpoint on the same seeds
    color_<level>  every material's and geom's RGB, and the floor and sky textures, shifted by a uniform
                   draw within +-0.1 (easy), 0.2 (medium), 0.3 (hard) per channel, clipped to [0, 1]
                   (the Distracting Control Suite's scheme on mat_rgba; one draw per row / texture)
    camera_<level> the rendering camera moved by a uniform draw within +-0.1 m (easy) / 0.3 m (hard) per
                   axis and turned about a random axis by a uniform angle within +-5 / 15 degrees
    light          each light's direction turned by up to 30 degrees about a random axis, its diffuse
                   colour scaled per channel by a uniform factor in [0.5, 1.5] (clipped to [0, 1])

Writes <run_dir>/generalization.csv (one row per setting) and <run_dir>/generalization.json (provenance).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ccfdm.harness import cfg as config_lib
from ccfdm.harness.envs import DMCEnv, configure_gl, env_kwargs
from ccfdm.harness.protocol import EVAL_SEED_OFFSET, evaluate_policy
from ccfdm.harness.checkpoints import RunLoadError, default_checkpoint, load_run, run_like_training
from ccfdm.harness.records import GENERALIZATION_NAMES, atomic_write_text, now_iso
from ccfdm.harness.runtime import base_meta
from ccfdm.harness.runtime import resolve_device

SUITE_VERSION = 1
CSV_FIELDS = ["setting", "episodes", "mean_return", "std_return", "episode_returns", "checkpoint_env_step",
              "suite_version"]


@dataclass(frozen=True)
class Setting:
    color: float = 0.0           # max RGB shift per channel (0-1 scale)
    camera_shift: float = 0.0    # max camera offset per axis, metres
    camera_rotate: float = 0.0   # max camera rotation, degrees
    light_rotate: float = 0.0    # max light-direction rotation, degrees
    light_scale: float = 0.0     # diffuse colour scaled by U[1 - s, 1 + s] per channel


SETTINGS = {
    "clean": Setting(),
    "color_easy": Setting(color=0.1),
    "color_medium": Setting(color=0.2),
    "color_hard": Setting(color=0.3),
    "camera_easy": Setting(camera_shift=0.1, camera_rotate=5.0),
    "camera_hard": Setting(camera_shift=0.3, camera_rotate=15.0),
    "light": Setting(light_rotate=30.0, light_scale=0.5),
}


def episode_rng(setting: str, episode: int) -> np.random.Generator:
    """The draws of one (setting, episode): the same on every machine and call."""
    return np.random.default_rng(np.random.SeedSequence([SUITE_VERSION, zlib.crc32(setting.encode()), episode]))


def _axis_angle_quat(rng: np.random.Generator, max_degrees: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.deg2rad(rng.uniform(-max_degrees, max_degrees))
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _rotate(v: np.ndarray, q: np.ndarray) -> np.ndarray:
    qv = np.concatenate([[0.0], v])
    conj = q * np.array([1, -1, -1, -1])
    return _quat_mul(_quat_mul(q, qv), conj)[1:]


class Perturber:
    """Applies a setting's draws to the rendering fields of one physics' model, from the originals."""

    def __init__(self, physics, camera_id: int = 0):
        self.physics, self.camera_id = physics, camera_id
        m = physics.model
        self.original = {name: getattr(m, name).copy() for name in
                         ("mat_rgba", "geom_rgba", "cam_pos", "cam_quat", "light_dir", "light_diffuse")}
        self.textures = list(range(m.ntex))  # the floor grid and the skybox in the suite's tasks
        self.original_tex = m.tex_data.copy()
        self._tex_dirty = False

    def _texture_view(self, i: int) -> slice:
        m = self.physics.model
        size = int(m.tex_height[i]) * int(m.tex_width[i]) * int(m.tex_nchannel[i])
        return slice(int(m.tex_adr[i]), int(m.tex_adr[i]) + size)

    def _upload_textures(self) -> None:
        import mujoco  # lazy: mujoco fixes its GL backend when imported, after configure_gl has chosen it

        contexts = self.physics.contexts  # created by the first render
        with contexts.gl.make_current() as ctx:
            for i in self.textures:
                ctx.call(mujoco.mjr_uploadTexture, self.physics.model.ptr, contexts.mujoco.ptr, i)

    def apply(self, setting: Setting, rng: np.random.Generator) -> None:
        m = self.physics.model
        for name, value in self.original.items():
            getattr(m, name)[:] = value
        recolour = setting.color > 0
        if recolour or self._tex_dirty:
            m.tex_data[:] = self.original_tex
        if recolour:
            c = setting.color
            for name in ("mat_rgba", "geom_rgba"):
                rgba = getattr(m, name)
                rgba[:, :3] = np.clip(rgba[:, :3] + rng.uniform(-c, c, (len(rgba), 3)), 0.0, 1.0)
            for i in self.textures:
                view = self._texture_view(i)
                nch = int(m.tex_nchannel[i])
                pixels = m.tex_data[view].reshape(-1, nch).astype(np.float32)
                shift = np.zeros(nch, np.float32)
                shift[:3] = rng.uniform(-c, c, 3) * 255.0
                m.tex_data[view] = np.clip(pixels + shift, 0, 255).astype(np.uint8).ravel()
        if recolour or self._tex_dirty:
            self._upload_textures()
            self._tex_dirty = recolour
        if setting.camera_shift or setting.camera_rotate:
            cam = self.camera_id
            m.cam_pos[cam] = m.cam_pos[cam] + rng.uniform(-setting.camera_shift, setting.camera_shift, 3)
            m.cam_quat[cam] = _quat_mul(_axis_angle_quat(rng, setting.camera_rotate), m.cam_quat[cam])
        if setting.light_rotate or setting.light_scale:
            for i in range(m.nlight):
                m.light_dir[i] = _rotate(m.light_dir[i], _axis_angle_quat(rng, setting.light_rotate))
                s = setting.light_scale
                m.light_diffuse[i] = np.clip(m.light_diffuse[i] * rng.uniform(1 - s, 1 + s, 3), 0.0, 1.0)


class GeneralizeError(Exception):
    """Bad input: one line, exit 2."""


def parse_settings(text: str | None) -> list[str]:
    names = list(SETTINGS) if not text else [s.strip() for s in text.split(",") if s.strip()]
    for name in names:
        if name not in SETTINGS:
            raise GeneralizeError(f"--settings: unknown setting {name!r}; the suite (version {SUITE_VERSION}) has "
                                  f"{', '.join(SETTINGS)}")
    if "clean" not in names:
        names.insert(0, "clean")  # the ratio's denominator
    return names


def evaluate(run_dir: Path, checkpoint: Path | None = None, settings: list[str] | None = None,
             episodes: int | None = None, device: str = "auto") -> list[dict]:
    """One row per setting (CSV_FIELDS); the run's own evaluation seeds and episode count by default."""

    settings = settings or list(SETTINGS)
    try:
        cfg, state, ckpt, env_step = load_run(run_dir, checkpoint)
    except RunLoadError as err:
        raise GeneralizeError(str(err)) from None
    if cfg.agent.obs_type != "pixels":
        raise GeneralizeError(f"{run_dir}: agent {cfg.agent.name} sees states, not pixels: nothing to perturb")
    configure_gl(None if cfg.env.get("gl", "auto") == "auto" else cfg.env.gl)
    n = int(episodes or cfg.train.eval_episodes)
    threads = torch.get_num_threads()
    try:
        return _evaluate_settings(cfg, state, run_dir, settings, n, env_step, device)
    finally:
        torch.set_num_threads(threads)  # run_like_training set the run's own count


def _evaluate_settings(cfg, state, run_dir, settings, n, env_step, device) -> list[dict]:
    """The episodes of each setting, on one agent computing as the run did."""
    agent = None
    rows = []
    for name in settings:
        # A fresh evaluation env per setting: every setting plays the same episode seeds.
        env = DMCEnv(cfg.task, seed=int(cfg.seed) + EVAL_SEED_OFFSET, **env_kwargs(cfg))
        if agent is None:
            agent = config_lib.instantiate_agent(cfg, env.spec.obs_shape, env.spec.action_shape,
                                                 resolve_device(device))
            agent.load_state_dict(state["agent"])
            run_like_training(agent, run_dir)  # clean then repeats the run's own evaluation to the digit
        env.render()  # GL contexts exist before any texture upload
        perturber = Perturber(env.physics, int(cfg.env.camera_id))
        returns = evaluate_policy(agent, env, n, before_episode=lambda ep: perturber.apply(
            SETTINGS[name], episode_rng(name, ep)))
        rows.append({"setting": name, "episodes": n, "mean_return": f"{np.mean(returns):.4f}",
                     "std_return": f"{np.std(returns):.4f}", "episode_returns": ";".join(f"{r:.4f}" for r in returns),
                     "checkpoint_env_step": env_step, "suite_version": SUITE_VERSION})
        print(f"{name:<14} {np.mean(returns):8.1f} +- {np.std(returns):6.1f}", file=sys.stderr, flush=True)
    return rows


def write(run_dir: Path, rows: list[dict], checkpoint: Path, device_label: str) -> Path:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    path = run_dir / GENERALIZATION_NAMES[0]
    atomic_write_text(path, buf.getvalue())
    meta = {**base_meta(torch.device(device_label)), "time": now_iso(), "suite_version": SUITE_VERSION,
            "checkpoint": checkpoint.name, "settings": {r["setting"]: asdict(SETTINGS[r["setting"]]) for r in rows}}
    meta.pop("argv", None)  # absolute paths of this machine; the settings say what ran
    atomic_write_text(run_dir / GENERALIZATION_NAMES[1], json.dumps(meta, indent=2, default=str) + "\n")
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ccfdm.generalize", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="default: <run_dir>/checkpoints/latest.pt, else <run_dir>/final_agent.pt")
    p.add_argument("--settings", default=None, help=f"comma-separated subset of {', '.join(SETTINGS)} (clean always)")
    p.add_argument("--episodes", type=int, default=None, help="per setting (default: the run's eval_episodes)")
    p.add_argument("--device", default="auto")
    args = p.parse_args(argv)
    try:
        if args.episodes is not None and args.episodes < 1:
            raise GeneralizeError(f"--episodes: must be >= 1, got {args.episodes}")
        settings = parse_settings(args.settings)
        checkpoint = args.checkpoint or default_checkpoint(args.run_dir)
        rows = evaluate(args.run_dir, checkpoint, settings, args.episodes, args.device)
    except GeneralizeError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(write(args.run_dir, rows, checkpoint, str(resolve_device(args.device))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
