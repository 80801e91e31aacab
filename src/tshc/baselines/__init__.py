"""Baselines of Experiment 1: OpenAI-ES in numpy (:mod:`tshc.baselines.openai_es`) and the
stable-baselines3 methods PPO, DDPG and SAC+HER (:mod:`tshc.baselines.sb3`, needs ``pip install tshc[baselines]``);
baselines of ``tshc reproduce compare``: CasADi MPC (:mod:`tshc.baselines.mpc`), CMA-ES (:mod:`tshc.baselines.cmaes`)
and energy swing-up + LQR (:mod:`tshc.baselines.lqr`), needing ``pip install tshc[compare]``.

Nothing here is imported by the core package; :mod:`tshc.baselines.sb3` is the only module that imports torch, and
mpc, cmaes and lqr the only ones importing casadi, cma and control. :func:`cart_pole_advance` is the closed-loop
step the cart-pole baselines share.
"""


def cart_pole_advance(z: tuple, force: float, plant, tol: float, run: int) -> tuple[tuple, int, bool]:
    """One closed-loop step of a cart-pole baseline with semantics §7's step, crash and goal tests: ``(next
    state, consecutive steps with the pole within tol of upright, crashed)`` (``force`` already in its window)."""
    import math

    from tshc.plants import cartpole as cp
    from tshc.plants import wrap

    z = tuple(float(v) for v in cp.step(z, (force,), plant, plant.ts))
    if not all(math.isfinite(v) for v in z) or abs(z[0]) > plant.track_limit:
        return z, run, True
    return z, (run + 1 if abs(wrap(z[2])) <= tol else 0), False
