"""Why a closed-loop run ended where it did: one cause per run, from its summary.

:data:`CAUSES` in order of precedence: a run that raised is a ``crash`` (the caller names it: the loop re-raises);
one whose chassis left the terrain or lies tipped over ``fell``; the stuck watchdog's stop is ``stuck``
(:attr:`m4jax.loop.run.LoopConfig.stuck_s`); a run that used its whole time is a ``timeout``; one that stopped short
of the goal with its last replans failed, or never had a plan, is a ``plan failure``; one that stopped short with
a plan it finished is ``short`` (the plan's end was not the goal: a snapped goal beyond the final approach).
"""

from __future__ import annotations

CAUSES = ("success", "crash", "fell", "stuck", "timeout", "plan failure", "short")
"""Every value :func:`cause` returns (``crash`` only where the caller caught the loop's exception)."""


def cause(summary: dict) -> str:
    """The cause (one of :data:`CAUSES`) of a :func:`m4jax.loop.run.run` summary."""
    status = str(summary.get("status", ""))
    if status.startswith("crashed"):
        return "crash"
    if summary.get("success"):
        return "success"
    if "fell off" in status or "tipped over" in status or summary.get("tipped"):
        return "fell"
    if "stuck" in status:
        return "stuck"
    if "time limit" in status:
        return "timeout"
    if summary.get("plans", 0) == 0 or summary.get("last_plan_failed"):
        return "plan failure"
    return "short"
