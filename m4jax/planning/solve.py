"""Exact cost-to-go over (mode, cell) by Gauss-Seidel (min, +) sweeps: value iteration without a heap.

``value[m, r, c]`` is the least energy from state (m, r, c) to the goal. It is the unique fixed point of

    V[m, c] = min( min_d move[m, d, c] + V[m, c + d],  min_b switch[m, b, c] + V[b, c] ),  V[goal] = 0,

reached from V = inf by monotone relaxation; since all costs are >= 0 the fixed point is the shortest-path
distance (what Dijkstra computes). Two sweep schedules, same fixed point:

* ``"lines"`` (default on CPU): a round is four sweeps - rows up, rows down, columns right, columns left. A
  sweep visits lines one after another (``lax.scan``) and relaxes each line from the line just updated
  (three moves: straight and both diagonals) and then across modes, so one sweep carries a value along any
  path that stays inside its 90-degree cone, however long. Rounds needed ~ number of cone changes along
  the optimal path (a handful on terrain), not one per cell as in a plain wavefront.
* ``"scan"`` (default on GPU): every sweep is fully parallel. Along each of the 8 directions a whole line
  is one (min, +) recurrence d_i = min(v_i, w_i + d_{i+1}) whose maps x -> min(a, b + x) compose
  associatively, so ``jax.lax.associative_scan`` solves all lines at once in log depth (diagonals on a
  skewed copy). REFERENCE §4 explains why sequential line scans are the GPU anti-pattern.
Both stop when a round changes nothing (bit-exact), so the result does not depend on a tolerance.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from m4jax.planning.costmap import DIRS

INF = jnp.inf


def _line_step(nxt, inp):
    """Relax one line from the line after it, then across modes. nxt, v: (M, K); w: (3, M, K); s: (M, M, K)."""
    v, w, s = inp
    pad = jnp.full_like(nxt[:, :1], INF)
    lo = jnp.concatenate([pad, nxt[:, :-1]], axis=1)  # neighbour at k - 1
    hi = jnp.concatenate([nxt[:, 1:], pad], axis=1)  # neighbour at k + 1
    v = jnp.minimum(v, jnp.minimum(jnp.minimum(w[0] + lo, w[1] + nxt), w[2] + hi))
    v = jnp.minimum(v, jnp.min(s + v[None, :, :], axis=1))
    return v, v


def _sweep(v_lines, w_lines, s_lines, reverse: bool):
    init = jnp.full_like(v_lines[0], INF)
    _, out = jax.lax.scan(_line_step, init, (v_lines, w_lines, s_lines), reverse=reverse)
    return out


def _line_weights(move, switch):
    """Pre-arrange move/switch costs for the four line sweeps (done once per solve)."""
    idx = {d: i for i, d in enumerate(DIRS)}

    def pick(ds):  # (M, 3, H, W) in [k-1, k, k+1] neighbour order
        return move[:, [idx[d] for d in ds]]

    rows_from_next = pick(((1, -1), (1, 0), (1, 1))).transpose(2, 1, 0, 3)  # (H, 3, M, W)
    rows_from_prev = pick(((-1, -1), (-1, 0), (-1, 1))).transpose(2, 1, 0, 3)
    cols_from_next = pick(((-1, 1), (0, 1), (1, 1))).transpose(3, 1, 0, 2)  # (W, 3, M, H)
    cols_from_prev = pick(((-1, -1), (0, -1), (1, -1))).transpose(3, 1, 0, 2)
    s_rows = switch.transpose(2, 0, 1, 3)  # (H, M, M, W)
    s_cols = switch.transpose(3, 0, 1, 2)  # (W, M, M, H)
    return rows_from_next, rows_from_prev, cols_from_next, cols_from_prev, s_rows, s_cols


def _round_lines(v, pre):
    rn, rp, cn, cp, sr, sc = pre
    vr = v.transpose(1, 0, 2)  # (H, M, W)
    vr = _sweep(vr, rn, sr, reverse=True)
    vr = _sweep(vr, rp, sr, reverse=False)
    vc = vr.transpose(2, 1, 0)  # (W, M, H)
    vc = _sweep(vc, cn, sc, reverse=True)
    vc = _sweep(vc, cp, sc, reverse=False)
    return vc.transpose(1, 2, 0)


# ---- fully parallel schedule -------------------------------------------------------------------------


def _compose(x, y):
    """(min, +) composition for a reverse scan: y is the outer (earlier) map, x the inner accumulated one."""
    ax, bx = x
    ay, by = y
    return jnp.minimum(ay, by + ax), by + bx


def _relax_axis(v, w, axis: int, reverse: bool):
    """d_i = min(v_i, w_i + d_{i+1}) along ``axis`` (or from i-1 when not reverse), all lines at once."""
    a, _ = jax.lax.associative_scan(_compose, (v, w), reverse=reverse, axis=axis)
    return a


def _skew(x, anti: bool):
    """Shift row r by r (or -r) so diagonals become columns: (..., H, W) -> (..., H, W + H - 1), inf-padded."""
    h, w = x.shape[-2:]
    pad = [(0, 0)] * (x.ndim - 2) + [(0, 0), (0, h - 1)]
    xp = jnp.pad(x, pad, constant_values=INF)
    rows = jnp.arange(h)
    shifts = rows if anti else (h - 1 - rows)
    return jax.vmap(lambda row, s: jnp.roll(row, s, axis=-1), in_axes=(-2, 0), out_axes=-2)(xp, shifts)


def _unskew(x, w: int, anti: bool):
    h = x.shape[-2]
    rows = jnp.arange(h)
    shifts = rows if anti else (h - 1 - rows)
    back = jax.vmap(lambda row, s: jnp.roll(row, -s, axis=-1), in_axes=(-2, 0), out_axes=-2)(x, shifts)
    return back[..., :w]


def _round_scan(v, move, switch):
    h, w = v.shape[-2:]
    for d, (dr, dc) in enumerate(DIRS):
        wd = move[:, d]
        if dr == 0:  # along rows: V[c] from V[c + dc]
            v = _relax_axis(v, wd, axis=2, reverse=dc > 0)
        elif dc == 0:
            v = _relax_axis(v, wd, axis=1, reverse=dr > 0)
        else:  # (dr, dc) diagonal: on the skewed grid the neighbour is in the same column, next row
            anti = dr != dc
            vs = _relax_axis(_skew(v, anti), _skew(wd, anti), axis=1, reverse=dr > 0)
            v = jnp.minimum(v, _unskew(vs, w, anti))
        v = jnp.minimum(v, jnp.min(switch + v[None], axis=1))
    return v


# ---- driver -------------------------------------------------------------------------------------------


@partial(jax.jit, static_argnames=("method", "max_rounds"))
def solve_value(move, switch, goal_value, *, method: str = "lines", max_rounds: int = 100_000):
    """Cost-to-go from an initial value array (0 at goal states, inf elsewhere).

    Args:
        move: ``(M, 8, H, W)`` move costs, inf = forbidden.
        switch: ``(M, M, H, W)`` switch costs, inf = forbidden.
        goal_value: ``(M, H, W)`` initial values (0 at the goal states, inf elsewhere; other finite
            values act as exit costs).
        method: ``"lines"`` or ``"scan"`` (see module docstring).
    Returns:
        ``(value, rounds)``; rounds == max_rounds means it stopped before converging.
    """
    v0 = jnp.asarray(goal_value, jnp.float32)
    if method == "lines":
        pre = _line_weights(move, switch)
        step = lambda v: _round_lines(v, pre)  # noqa: E731
    elif method == "scan":
        step = lambda v: _round_scan(v, move, switch)  # noqa: E731
    else:
        raise ValueError(f"unknown method {method!r}; use 'lines' or 'scan'")
    v0 = jnp.minimum(v0, jnp.min(switch + v0[None], axis=1))

    def cond(c):
        _, changed, k = c
        return changed & (k < max_rounds)

    def body(c):
        v, _, k = c
        nv = step(v)
        return nv, jnp.any(nv != v), k + 1

    v, _, rounds = jax.lax.while_loop(cond, body, (v0, jnp.array(True), jnp.array(0)))
    return v, rounds


def default_method() -> str:
    return "lines" if jax.default_backend() == "cpu" else "scan"


def goal_values(shape_mhw, goal_rc, goal_modes_mask):
    """(M, H, W) array: 0 at (m, goal) for modes in the mask, inf elsewhere. Works under vmap/jit."""
    m, h, w = shape_mhw
    rr = jnp.arange(h)[:, None] == goal_rc[0]
    cc = jnp.arange(w)[None, :] == goal_rc[1]
    at_goal = (rr & cc)[None] & jnp.asarray(goal_modes_mask)[:, None, None]
    return jnp.where(at_goal, 0.0, INF).astype(jnp.float32)
