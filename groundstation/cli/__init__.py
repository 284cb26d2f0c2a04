"""The composition layer: the ``groundstation`` command, one module per subcommand, and the one place
that puts drivers, the flight loop, the logs and the dashboard together (:mod:`.session`,
:mod:`.simvehicle`)."""

from groundstation.cli.main import main

__all__ = ["main"]
