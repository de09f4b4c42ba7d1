"""The river: axis and profile.

The axis gives linear referencing (km, lateral offset); the profile gives depth,
cross-section and stream.
"""
