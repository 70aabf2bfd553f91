"""Batched label rollouts: MJX (vmapped, sharded over local devices) and the C MuJoCo reference.

``Labeler(cfg)(crops)`` runs one rollout per crop on MJX and returns a :class:`LabelResult`;
``reference_labels(cfg, crops)`` runs the identical recipe on C MuJoCo, one ``MjModel`` per crop.
Both start from the same state and hold the same constant control, so they differ only by the engines'
contact and solver details (tests/test_sim_mjx.py checks the agreement).

Sharding: the batch axis is split over a 1-D ``jax.sharding.Mesh`` of the local devices. Work goes in
chunks of ``per_device_batch * n_devices`` rollouts, so every device always runs the same compiled
per-device program on ``per_device_batch`` rollouts, whatever the device count: labels do not depend on
how many devices share the work (padding rollouts at the end are computed and dropped).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from m4jax.sim.crops import HFIELD_Z_SCALE, crop_to_hfield
from m4jax.sim.env import M4Env, initial_qpos
from m4jax.sim.labels import LabelConfig, LabelResult, apply_recipe
from m4jax.sim.model import hfield_xy, load_model
from m4jax.sim.modes import mode_ctrl
from m4jax.terrain.patches import crop_jax


def _check_crops(cfg: LabelConfig, crops) -> np.ndarray:
    crops = np.asarray(crops)
    n = cfg.model.hfield_cells
    if crops.ndim != 3 or crops.shape[1:] != (n, n):
        raise ValueError(f"crops must be (B, {n}, {n}) heights in metres, got shape {crops.shape}")
    if not np.isfinite(crops).all():
        raise ValueError("crops contain non-finite heights; fill holes before labelling")
    return crops


class Labeler:
    """MJX label rollouts for one config, sharded over ``devices`` (default: all local devices)."""

    def __init__(self, cfg: LabelConfig = LabelConfig(), devices: Sequence[jax.Device] | None = None,
                 per_device_batch: int = 256):
        self.cfg = cfg
        self.env = M4Env(cfg)
        self.devices = list(devices) if devices is not None else jax.local_devices()
        self.per_device_batch = int(per_device_batch)
        self.mesh = Mesh(np.array(self.devices), ("batch",))
        self._batch = NamedSharding(self.mesh, PartitionSpec("batch"))
        self._repl = NamedSharding(self.mesh, PartitionSpec())
        self.xs = hfield_xy(cfg.model)
        self._physics = jax.jit(jax.vmap(self._one), in_shardings=self._batch, out_shardings=self._batch)
        self._crop = jax.jit(
            jax.vmap(self._crop_one, in_axes=(None, 0, 0, 0, 0)),
            in_shardings=(self._repl, self._batch, self._batch, self._batch, self._batch),
            out_shardings=self._batch,
        )

    @property
    def chunk(self) -> int:
        """Rollouts per compiled call: ``per_device_batch`` times the number of devices."""
        return self.per_device_batch * len(self.devices)

    def _crop_one(self, terrains, tidx, x, y, yaw):
        return crop_jax(terrains[tidx], self.cfg.model.resolution_m, x, y, yaw, self.xs)

    def _one(self, crop):
        hfield, ground = crop_to_hfield(crop, self.xs, jnp)
        s = self.env.rollout(hfield, ground)
        return {
            "advance": s.data.qpos[0] - s.x_settle,
            "tail": s.data.qpos[0] - s.x_stuck,
            "min_up": s.min_up,
            "energy": s.energy,
            "final_pos": s.data.qpos[:3],
        }

    def _run_chunks(self, n: int, make_crops: Callable[[int, int], jax.Array], progress=None) -> dict:
        outs = []
        for a in range(0, n, self.chunk):
            crops = make_crops(a, min(a + self.chunk, n))
            res = jax.device_get(self._physics(crops))
            outs.append({k: v[: min(self.chunk, n - a)] for k, v in res.items()})
            if progress is not None:
                progress(min(self.chunk, n - a))
        return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]} if outs else {}

    def _pad(self, arr: np.ndarray, a: int, b: int) -> np.ndarray:
        part = arr[a:b]
        if len(part) < self.chunk:
            part = np.concatenate([part, np.repeat(part[:1], self.chunk - len(part), axis=0)])
        return part

    def from_crops(self, crops, progress=None) -> LabelResult:
        """Label rollouts on given ``(B, n, n)`` crops (metres)."""
        crops = _check_crops(self.cfg, crops).astype(np.float32)
        out = self._run_chunks(
            len(crops), lambda a, b: jax.device_put(self._pad(crops, a, b), self._batch), progress
        )
        return self._result(out)

    def from_poses(self, terrains, tidx, x, y, yaw, progress=None) -> LabelResult:
        """Label rollouts at poses on a stack of terrains ``(T, H, W)`` (spacing = ``cfg.model.resolution_m``)."""
        terrains = jax.device_put(np.asarray(terrains, np.float32), self._repl)
        tidx = np.asarray(tidx, np.int32)
        x, y, yaw = (np.asarray(v, np.float32) for v in (x, y, yaw))

        def make(a, b):
            args = [jax.device_put(self._pad(v, a, b), self._batch) for v in (tidx, x, y, yaw)]
            return self._crop(terrains, *args)

        out = self._run_chunks(len(tidx), make, progress)
        return self._result(out)

    def _result(self, out: dict) -> LabelResult:
        return LabelResult(
            label=apply_recipe(self.cfg, out["advance"], out["tail"], out["min_up"]).astype(np.uint8),
            advance_m=out["advance"].astype(np.float32),
            tail_m=out["tail"].astype(np.float32),
            min_up=out["min_up"].astype(np.float32),
            energy_J=out["energy"].astype(np.float32),
            final_pos=out["final_pos"].astype(np.float32),
        )


_LABELERS: dict = {}


def label_batch(cfg: LabelConfig, crops, devices=None, per_device_batch: int = 256):
    """MJX labels for ``crops`` ``(B, n, n)`` metres (``n = cfg.model.hfield_cells``) with a cached
    :class:`Labeler` (compiled once per config); a :class:`LabelResult` of ``(B,)`` arrays."""
    key = (cfg, tuple(devices) if devices else None, per_device_batch)
    if key not in _LABELERS:
        _LABELERS[key] = Labeler(cfg, devices, per_device_batch)
    return _LABELERS[key].from_crops(crops)


def reference_labels(cfg: LabelConfig, crops) -> LabelResult:
    """The identical recipe on C MuJoCo (float64), one rollout per ``(B, n, n)`` crop (metres); a
    :class:`LabelResult` of ``(B,)`` arrays."""
    crops = _check_crops(cfg, crops).astype(np.float64)
    m = load_model(cfg.model)
    m.hfield_size[0, 2] = HFIELD_Z_SCALE
    d = mujoco.MjData(m)
    xs = hfield_xy(cfg.model)
    q0, z_above = initial_qpos(cfg, 0.0)
    ctrl = mode_ctrl(cfg.ground_mode, m.nu)
    acc = {"advance": [], "tail": [], "min_up": [], "energy": [], "final_pos": []}
    for crop in crops:
        hfield, ground = crop_to_hfield(crop, xs)
        m.hfield_data[:] = hfield
        mujoco.mj_resetData(m, d)
        d.qpos[:] = q0
        d.qpos[2] = ground + z_above
        d.ctrl[:] = ctrl
        x_settle = x_stuck = 0.0
        energy, min_up = 0.0, 1.0
        for t in range(1, cfg.n_steps + 1):
            mujoco.mj_step(m, d)
            x = d.qpos[0]
            if t == cfg.n_settle:
                x_settle = x
            if t == cfg.n_stuck:
                x_stuck = x
            if t > cfg.n_settle:
                energy += np.sum(np.abs(d.qfrc_actuator[6:] * d.qvel[6:])) * cfg.dt
                up_z = 1.0 - 2.0 * (d.qpos[4] ** 2 + d.qpos[5] ** 2)
                min_up = min(min_up, up_z)
        acc["advance"].append(d.qpos[0] - x_settle)
        acc["tail"].append(d.qpos[0] - x_stuck)
        acc["min_up"].append(min_up)
        acc["energy"].append(energy)
        acc["final_pos"].append(d.qpos[:3].copy())
    out = {k: np.asarray(v) for k, v in acc.items()}
    res = LabelResult(
        label=apply_recipe(cfg, out["advance"], out["tail"], out["min_up"]).astype(np.uint8),
        advance_m=out["advance"].astype(np.float32),
        tail_m=out["tail"].astype(np.float32),
        min_up=out["min_up"].astype(np.float32),
        energy_J=out["energy"].astype(np.float32),
        final_pos=out["final_pos"].astype(np.float32),
    )
    return res
