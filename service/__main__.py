"""``python -m service`` is the ``dampwatch`` command."""

from service.cli import run

run()
