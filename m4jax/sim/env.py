"""The MJX environment of one label rollout: pure ``reset`` and ``step`` over a small pytree state.

Follows mujoco_playground's shape: the env object holds the static model and config; ``reset(hfield, ground)``
and ``step(state)`` are pure and vmap over a batch whose height fields differ (``hfield_data`` is swapped
into the model per environment, same ``nrow``/``ncol`` for all).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax_dataclasses as jdc
import numpy as np

from m4jax.robot import HIP_QPOS_ADR
from m4jax.sim._mjx import mjx
from m4jax.sim.crops import HFIELD_Z_SCALE
from m4jax.sim.labels import LabelConfig
from m4jax.sim.model import load_model
from m4jax.sim.modes import mode_ctrl


@jdc.pytree_dataclass
class RolloutState:
    """The state of one rollout (vmapped: every field gains a leading ``(B,)`` axis); scalars are ``()``."""

    data: mjx.Data
    hfield: jax.Array
    """``(n*n,)`` height-field data of this environment."""
    t: jax.Array
    """Steps taken."""
    x_settle: jax.Array
    """Chassis x at the start of the label window."""
    x_stuck: jax.Array
    """Chassis x at the start of the stuck tail."""
    energy: jax.Array
    """float32 mechanical energy so far in the window (J)."""
    min_up: jax.Array
    """float32 least z of the chassis up axis so far."""


def initial_qpos(cfg: LabelConfig, ground_m) -> np.ndarray:
    """Start pose ``(15,)`` qpos and the spawn height above ground (m): at the crop centre, heading +x, wheels ``SPAWN_CLEARANCE_M`` above ``ground_m``, hips posed.

    ``ground_m`` is the highest terrain under the footprint in height-field coordinates (metres).
    """
    from m4jax.sim.crops import SPAWN_CLEARANCE_M

    mode = cfg.ground_mode
    q = np.zeros(15)
    q[3] = 1.0
    q[list(HIP_QPOS_ADR)] = mode_ctrl(mode)[:4]
    return q, mode.ride_height_m() + SPAWN_CLEARANCE_M


class M4Env:
    """Label rollouts of the M4 on MJX for one :class:`LabelConfig`."""

    def __init__(self, cfg: LabelConfig = LabelConfig()):
        self.cfg = cfg
        self.mj = load_model(cfg.model)
        self.mj.hfield_size[0, 2] = HFIELD_Z_SCALE
        self.mx = mjx.put_model(self.mj, impl="jax")
        self.d0 = mjx.make_data(self.mj, impl="jax")
        q, self._z_above_ground = initial_qpos(cfg, 0.0)
        self._q0 = jnp.asarray(q, jnp.float32)
        self._ctrl = jnp.asarray(mode_ctrl(cfg.ground_mode, self.mj.nu), jnp.float32)
        self._nq_free = 7
        self._nv_free = 6

    def reset(self, hfield: jax.Array, ground_m: jax.Array) -> RolloutState:
        """Drop the robot on ``hfield`` ``(n*n,)`` (height-field data in [0, 1]) above ``ground_m`` ``()`` metres."""
        qpos = self._q0.at[2].set(ground_m + self._z_above_ground)
        data = self.d0.replace(qpos=qpos, ctrl=self._ctrl)
        zero = jnp.zeros((), jnp.float32)
        return RolloutState(data, hfield, jnp.zeros((), jnp.int32), zero, zero, zero, jnp.ones((), jnp.float32))

    def step(self, s: RolloutState) -> RolloutState:
        """One physics step under the mode's constant control, updating the window's running summaries."""
        cfg = self.cfg
        m = self.mx.replace(hfield_data=s.hfield)
        d = mjx.step(m, s.data)
        t = s.t + 1
        x = d.qpos[0]
        in_window = t > cfg.n_settle
        power = jnp.sum(jnp.abs(d.qfrc_actuator[self._nv_free :] * d.qvel[self._nv_free :]))
        xq, yq = d.qpos[4], d.qpos[5]
        up_z = 1.0 - 2.0 * (xq * xq + yq * yq)  # z component of the body z axis
        return RolloutState(
            data=d,
            hfield=s.hfield,
            t=t,
            x_settle=jnp.where(t == cfg.n_settle, x, s.x_settle),
            x_stuck=jnp.where(t == cfg.n_stuck, x, s.x_stuck),
            energy=s.energy + jnp.where(in_window, power * cfg.dt, 0.0),
            min_up=jnp.where(in_window, jnp.minimum(s.min_up, up_z), s.min_up),
        )

    def rollout(self, hfield: jax.Array, ground_m: jax.Array) -> RolloutState:
        """One full label rollout (``cfg.n_steps`` steps); vmap it for a batch."""
        s = self.reset(hfield, ground_m)
        return jax.lax.fori_loop(0, self.cfg.n_steps, lambda _, s: self.step(s), s)
