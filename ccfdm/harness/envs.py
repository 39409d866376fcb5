"""dm_control tasks as pixel (or state) environments, following the protocol of the published methods.

- action repeat: each agent step repeats the action for `action_repeat` physics steps and sums
  the rewards; budgets and scores count physics (env) steps;
- pixels: RGB `image_size` x `image_size` from camera 0, the last `frame_stack` frames stacked
  channels-first as uint8 (3 frames of 100x100 -> 9x100x100; DrQ-style configs render 84);
- time-limit ends are not terminal: the env reports `discount` = 1 at the last step.

The environment also hands out the newest frame alone (`last_frame`), so the replay can store
each frame once and rebuild stacks by index.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections import deque
from dataclasses import dataclass

import numpy as np

GL_BACKENDS = ("egl", "osmesa")

_PROBE = (
    "from dm_control import suite\n"
    "env = suite.load('cartpole', 'swingup')\n"
    "env.physics.render(8, 8, camera_id=0)\n"
)


def configure_gl(preferred: str | None = None) -> str:
    """Choose the headless GL backend before dm_control is imported; returns its name.

    Honours an explicit MUJOCO_GL. Otherwise tries EGL, then OSMesa, each in a subprocess (a
    backend cannot be switched once MuJoCo's rendering is imported), and fails with a clear
    message when neither renders.
    """
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    candidates = [preferred] if preferred else list(GL_BACKENDS)
    errors = {}
    for backend in candidates:
        env = dict(os.environ, MUJOCO_GL=backend)
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True)
        if proc.returncode == 0:
            os.environ["MUJOCO_GL"] = backend
            return backend
        errors[backend] = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
    detail = "; ".join(f"{b}: {e}" for b, e in errors.items())
    raise RuntimeError(
        "render.gl: no headless OpenGL backend works (" + detail + "). Install EGL or OSMesa "
        "(Debian: apt-get install libegl1 libgl1 libosmesa6, or run `make install`), "
        "or set MUJOCO_GL yourself."
    )


def import_suite():
    """dm_control.suite, imported only after a GL backend is chosen (dm_control fixes it at import)."""
    configure_gl()
    from dm_control import suite

    return suite


def split_task(task: str) -> tuple[str, str]:
    """'ball_in_cup_catch' -> ('ball_in_cup', 'catch'): the domain is the longest known prefix."""
    suite = import_suite()
    for domain, task_name in suite.ALL_TASKS:
        if f"{domain}_{task_name}" == task:
            return domain, task_name
    valid = sorted(f"{d}_{t}" for d, t in suite.ALL_TASKS)
    raise ValueError(f"task: unknown dm_control task {task!r}; valid tasks: {', '.join(valid)}")


def gl_renderer_string(physics) -> str:
    """The GL_RENDERER string of the context that rendered (e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)')."""
    try:
        from OpenGL import GL

        with physics.contexts.gl.make_current() as ctx:
            name = ctx.call(GL.glGetString, GL.GL_RENDERER)
        return name.decode() if isinstance(name, bytes) else str(name)
    except Exception as exc:  # the record says why rather than failing the run
        return f"unknown ({type(exc).__name__})"


@dataclass(frozen=True)
class EnvSpec:
    obs_shape: tuple[int, ...]  # the stacked observation the agent sees
    frame_shape: tuple[int, ...]  # one frame (or one state vector), what the replay stores
    frame_dtype: np.dtype
    action_shape: tuple[int, ...]
    frame_stack: int


def env_kwargs(cfg) -> dict:
    """DMCEnv's arguments (all but task and seed) for a run's config: training, viewing and generalization alike."""
    a = cfg.agent
    return dict(action_repeat=int(cfg.action_repeat), obs_type=a.obs_type, frame_stack=cfg.env.frame_stack,
                image_size=a.render_size, camera_id=cfg.env.camera_id, shadow_size=cfg.env.shadow_size)


class DMCEnv:
    """A dm_control suite task with action repeat and frame stacking.

    `obs_type="pixels"`: uint8 [3*frame_stack, H, W]; `obs_type="state"`: float32 [dim] (the
    flattened proprioceptive observation, for the SAC-state upper bound; no stacking).
    """

    def __init__(
        self,
        task: str,
        *,
        action_repeat: int,
        seed: int,
        obs_type: str = "pixels",
        frame_stack: int = 3,
        image_size: int = 100,
        camera_id: int = 0,
        shadow_size: int | None = None,
    ):
        suite = import_suite()
        domain, task_name = split_task(task)
        self.task = task
        self.action_repeat = action_repeat
        self.obs_type = obs_type
        self.image_size = image_size
        self.camera_id = camera_id
        self.frame_stack = frame_stack if obs_type == "pixels" else 1
        self._env = suite.load(domain, task_name, task_kwargs={"random": seed})
        if shadow_size is not None:  # must precede the first render (it sizes the GL buffers)
            self._env.physics.model.vis.quality.shadowsize = int(shadow_size)
        self.shadow_size = int(self._env.physics.model.vis.quality.shadowsize)
        spec = self._env.action_spec()
        if not (np.all(spec.minimum == -1) and np.all(spec.maximum == 1)):
            raise ValueError(f"task: {task} has actions outside [-1, 1], which the tanh policy assumes")
        self._frames: deque = deque(maxlen=self.frame_stack)
        self.last_frame: np.ndarray | None = None
        self.spec = self._make_spec(spec.shape)

    def _make_spec(self, action_shape) -> EnvSpec:
        if self.obs_type == "pixels":
            frame_shape = (3, self.image_size, self.image_size)
            obs_shape = (3 * self.frame_stack, self.image_size, self.image_size)
            dtype = np.dtype(np.uint8)
        else:
            dim = sum(int(np.prod(v.shape)) for v in self._env.observation_spec().values())
            frame_shape = obs_shape = (dim,)
            dtype = np.dtype(np.float32)
        return EnvSpec(obs_shape, frame_shape, dtype, tuple(action_shape), self.frame_stack)

    @property
    def physics(self):
        return self._env.physics

    # The task's RNG draws each episode's initial state: with it, an env resumes exactly at an episode end.
    def rng_state(self):
        return self._env.task.random.get_state()

    def set_rng_state(self, state) -> None:
        self._env.task.random.set_state(state)

    def render(self, size: int | None = None) -> np.ndarray:
        """RGB frame from the configured camera, HWC uint8."""
        size = size or self.image_size
        return self._env.physics.render(size, size, camera_id=self.camera_id)

    def _observe(self, time_step) -> np.ndarray:
        if self.obs_type == "pixels":
            return self.render().transpose(2, 0, 1).copy()
        return np.concatenate([np.asarray(v, np.float32).ravel() for v in time_step.observation.values()])

    def _stacked(self) -> np.ndarray:
        return np.concatenate(list(self._frames), axis=0)

    def reset(self) -> np.ndarray:
        time_step = self._env.reset()
        self.last_frame = self._observe(time_step)
        for _ in range(self.frame_stack):  # an episode starts with its first frame repeated
            self._frames.append(self.last_frame)
        return self._stacked()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, float]:
        """Returns (obs, reward summed over the repeat, episode_over, discount)."""
        reward = 0.0
        for _ in range(self.action_repeat):
            time_step = self._env.step(action)
            reward += time_step.reward or 0.0
            if time_step.last():
                break
        self.last_frame = self._observe(time_step)
        self._frames.append(self.last_frame)
        # dm_control reports discount 1.0 at a time-limit end: not terminal, bootstrap through it.
        return self._stacked(), reward, time_step.last(), float(time_step.discount)
