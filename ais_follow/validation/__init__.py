"""Stage 6, validate: the study's scenarios and reports.

Controllers (RL, IDM), scenarios, metrics, and the job that writes the report folder.
"""
