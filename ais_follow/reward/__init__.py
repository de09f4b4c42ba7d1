"""Stage 3, fit-reward: the reward and its calibration.

`function` is the reward, `fit` the time-gap fits, `job` the calibration that writes reward.toml.
"""
