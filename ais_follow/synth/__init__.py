"""Test bed: synthetic traffic and AIS with ground truth.

`traffic` simulates the fleet; `job` renders AIS files and the truth table.
"""
