"""``python -m ais_follow``: the ``aisfollow`` command line."""

from aisfollow_cli.main import run

run()
