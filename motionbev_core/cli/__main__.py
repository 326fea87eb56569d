"""``python -m motionbev_core.cli``: the ``motionbev`` command."""

from motionbev_core.cli.main import main

main()
