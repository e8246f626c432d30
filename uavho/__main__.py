"""``python -m uavho`` runs the command line."""

from uavho.cli.app import run

run()
