"""Baselines of Experiment 1: OpenAI-ES in numpy (:mod:`tshc.baselines.openai_es`) and the
stable-baselines3 methods PPO, DDPG and SAC+HER (:mod:`tshc.baselines.sb3`, needs ``pip install tshc[baselines]``).

Nothing here is imported by the core package; :mod:`tshc.baselines.sb3` is the only module that imports torch.
"""
