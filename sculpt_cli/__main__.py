"""``python -m sculpt_cli``: the same as the ``sculpt`` command."""

from .cli import run

run()
