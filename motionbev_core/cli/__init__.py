"""The ``motionbev`` command line: one typer app, commands grouped by job."""
