"""Stage 1, ingest: AIS files to canonical tracks.

Readers (`readers/`), the canonical schema, the cleaning rules and the job that writes tracks.
"""
