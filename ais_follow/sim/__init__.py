"""Stage 4, the simulated world.

Vessel dynamics, AR(1) processes, the batched simulator, the shared rollout and the gymnasium env.
"""
