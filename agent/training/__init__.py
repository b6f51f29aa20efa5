"""Training the informed prior: the goal-reaching environment, PPO, ONNX export, evaluation.

Needs the ``train`` extra (torch, stable-baselines3, gymnasium, onnx); flight does not.
"""
