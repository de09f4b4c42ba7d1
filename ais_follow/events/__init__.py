"""Stage 2, extract: following events on the river axis.

`core` holds the detection (pure functions of frames); `job` reads tracks and writes samples.
"""
