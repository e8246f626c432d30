"""``python -m uavho`` runs the command line."""

from cli.app import run

run()
