"""The ``aisfollow`` command line (a thin typer layer over :mod:`ais_follow`)."""
