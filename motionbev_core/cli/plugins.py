"""Commands that other installed packages add to ``motionbev``, by entry point.

A package declares ``name = module:function`` in the entry-point group :data:`GROUP`; the
function is a typer command and becomes ``motionbev name``. This is how the ROS adapter adds
``play``, ``record`` and ``demo`` without the core knowing its modules. While nothing registers
one of :data:`ROS_COMMANDS`, it stays in ``--help`` and answers with one line naming the extra.
"""

from __future__ import annotations

from collections.abc import Iterable
from importlib.metadata import EntryPoint, entry_points

import typer

from motionbev_core.cli.common import fail

GROUP = "motionbev.commands"
ROS_COMMANDS = ("play", "record", "demo")
ROS_HINT = ("install the ROS extra (pip install '.[ros]' in the source tree) or source a "
            "ROS 2 Jazzy install")


def needs_ros(command: str, reason: str) -> str:
    """The one-line error of a ROS-side command that cannot run here."""
    return f"`motionbev {command}` needs ROS 2 Jazzy ({reason}): {ROS_HINT}"


def register_plugins(app: typer.Typer, found: Iterable[EntryPoint] | None = None) -> list[str]:
    """Add the commands of ``found`` (default: the installed entry points) to ``app``.

    Returns the names added. A command whose entry point cannot be loaded, and every missing
    ROS command, is added as a stub that exits with one line saying why.
    """
    eps = entry_points(group=GROUP) if found is None else found
    added: list[str] = []
    failed: dict[str, str] = {}
    for ep in eps:
        if ep.name in added:   # the same package seen twice on the path: the first one wins
            continue
        try:
            command = ep.load()
        except Exception as exc:  # a broken plugin must not take the other commands down
            failed[ep.name] = f"its entry point {ep.value} failed to load: {exc}"
            continue
        app.command(ep.name)(command)
        added.append(ep.name)
    for name in (*ROS_COMMANDS, *failed):
        if name not in added:
            _add_stub(app, name, failed.get(name, "no installed package registers it"))
    return added


def _add_stub(app: typer.Typer, name: str, reason: str) -> None:
    def stub() -> None:
        fail(needs_ros(name, reason) if name in ROS_COMMANDS else f"`motionbev {name}`: {reason}")

    app.command(name, help=f"(unavailable: {reason})", context_settings={
        "allow_extra_args": True, "ignore_unknown_options": True})(stub)
