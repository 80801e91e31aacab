"""Baselines of Experiment 1: OpenAI-ES in numpy (:mod:`tshc.baselines.openai_es`) and the
stable-baselines3 methods PPO, DDPG and SAC+HER (:mod:`tshc.baselines.sb3`, needs ``pip install tshc[baselines]``);
baselines of ``tshc reproduce compare``: CasADi MPC (:mod:`tshc.baselines.mpc`), CMA-ES (:mod:`tshc.baselines.cmaes`)
and energy swing-up + LQR (:mod:`tshc.baselines.lqr`), needing ``pip install tshc[compare]``.

Nothing here is imported by the core package; :mod:`tshc.baselines.sb3` is the only module that imports torch, and
mpc, cmaes and lqr the only ones importing casadi, cma and control.
"""
