"""Stage 5, train: reinforcement learning of the follower.

Training configs, evaluation, policy files, checkpoints, the stable-baselines3 backend and the job.
"""
