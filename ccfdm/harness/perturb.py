"""Visual perturbations of a dm_control scene: a fixed, versioned suite of changes to what the camera sees, for the
generalization evaluation (`ccfdm.generalize`) and the viewer (`ccfdm.view --setting`). Only rendering fields of
the model change (material, geom and texture colours, the camera's pose, the lights), never the physics; every
draw comes from a generator seeded by (suite version, setting, episode), so every number repeats. The settings:
`ccfdm/generalize.py`'s docstring and docs/tools.md.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

SUITE_VERSION = 1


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
