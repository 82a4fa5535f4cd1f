"""The ``uavtrack`` command line. Wrong input gets a one-line error and exit code 2.

Every option has a default; ``uavtrack COMMAND --help`` explains each. Options and config files
are validated before any work starts.

Exit codes: 0 done; 1 training stopped (:class:`~uavtrack.errors.TrainingError`); 2 bad input:
an argparse error, any other :class:`~uavtrack.errors.UavtrackError` (config, usage,
checkpoint, data) or an ``OSError`` (a path that cannot be read or written); 130 interrupted.
Anything else is a bug and keeps its traceback. ``UAVTRACK_DEBUG=1`` shows the traceback of the
exit-2 errors too.

The package: ``app`` assembles the parser from each command's ``add_arguments`` and dispatches
to its ``run``; one module per command (demo, train, evaluate, plot, curriculum, reproduce,
sweep, export, animate: options -> configs -> the library call); ``common`` holds what several
of them share. The library never imports this package; each command imports torch only inside
the functions that need it (demo, evaluate and animate run without it).
"""

from uavtrack.cli.app import COMMANDS as COMMANDS
from uavtrack.cli.app import build_parser, main
from uavtrack.errors import UsageError
from uavtrack.options import make_config

__all__ = ["UsageError", "build_parser", "main", "make_config"]
