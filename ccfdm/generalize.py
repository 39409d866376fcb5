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
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from ccfdm.harness import validation
from ccfdm.harness.benchmark import EVAL_SEED_OFFSET, evaluate_policy
from ccfdm.harness.checkpoints import RunLoadError, default_checkpoint, load_run, run_like_training
from ccfdm.harness.envs import DMCEnv, configure_gl, env_kwargs
from ccfdm.harness.perturb import SETTINGS, SUITE_VERSION, Perturber, episode_rng
from ccfdm.harness.provenance import now_iso
from ccfdm.harness.run_record import GENERALIZATION_CSV, GENERALIZATION_JSON, atomic_write_text
from ccfdm.harness.runtime import base_meta, resolve_device

CSV_FIELDS = ["setting", "episodes", "mean_return", "std_return", "episode_returns", "checkpoint_env_step",
              "suite_version"]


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
            agent = validation.instantiate_agent(cfg, env.spec.obs_shape, env.spec.action_shape,
                                                 resolve_device(device))
            agent.load_state_dict(state["agent"])
            run_like_training(agent, run_dir)  # clean then repeats the run's own evaluation to the digit
        env.render()  # GL contexts exist before any texture upload
        perturber = Perturber(env.physics, int(cfg.env.camera_id))
        returns = evaluate_policy(agent, env, n, before_episode=lambda ep, perturber=perturber, name=name:
                                  perturber.apply(SETTINGS[name], episode_rng(name, ep)))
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
    path = run_dir / GENERALIZATION_CSV
    atomic_write_text(path, buf.getvalue())
    meta = {**base_meta(torch.device(device_label)), "time": now_iso(), "suite_version": SUITE_VERSION,
            "checkpoint": checkpoint.name, "settings": {r["setting"]: asdict(SETTINGS[r["setting"]]) for r in rows}}
    meta.pop("argv", None)  # absolute paths of this machine; the settings say what ran
    atomic_write_text(run_dir / GENERALIZATION_JSON, json.dumps(meta, indent=2, default=str) + "\n")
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
