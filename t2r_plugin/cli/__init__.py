"""The ``t2r`` command line: thin wrappers that parse arguments and call the library.

One module per subcommand (``t2r_plugin/cli/<name>.py``: ``add_parser`` and ``run``); this
module builds the parser and turns bad input into one line on stderr with exit status 2.

Light: ``--help``, ``--version``, ``synth``, ``create-data``, ``eval`` and ``stats`` import no
torch, mmcv, mmengine, mmdet3d or transformers (tests/foundation/test_startup.py checks it);
only ``infer`` and ``demo``, which need a model, import the training stack, inside their
handlers.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from typing import List, Optional

from t2r_plugin import __version__

#: One module per subcommand, each with ``add_parser(sub)``; imported when the parser is built
#: (they import nothing heavy at module level).
SUBCOMMANDS = ('synth', 'create_data', 'eval', 'stats', 'infer', 'demo')


def build_parser() -> argparse.ArgumentParser:
    """The ``t2r`` argument parser with every subcommand (building it imports nothing heavy)."""
    parser = argparse.ArgumentParser(
        prog='t2r', description='Talk2Radar tools for MMDetection3D (t2r-plugin).'
    )
    parser.add_argument('--version', action='version', version=f't2r-plugin {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name in SUBCOMMANDS:
        importlib.import_module(f'{__name__}.{name}').add_parser(sub)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Run ``t2r`` with ``argv`` (default: the process arguments).

    Returns:
        The exit status: 0 on success, 2 for bad input: data errors, bad values, and every
        ``OSError`` (missing, unreadable or unwritable paths), as one line on stderr naming the
        problem and the path. ``T2R_DEBUG=1`` keeps the traceback. Stopped by SIGINT
        (Ctrl-C), SIGTERM or SIGHUP: one ``interrupted`` line and 128 + the signal number
        (130, 143, 129), after the temporary files are removed; also where the signal's
        exception was lost on the way (in a weakref callback or ``__del__``): the stop is
        recorded and honoured at the next step or output (:mod:`t2r_plugin.interruption`).
        Run as the process's command
        (``argv`` None), it then ignores further stop signals until it exits, so that a second
        one arriving while it shuts down cannot end it with another status.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help()
        return 0
    from t2r_plugin.errors import InvalidInputError, StackMismatchError
    from t2r_plugin.interruption import (
        clear_stop,
        ignore_stop_signals,
        install_stop_handlers,
        raise_if_stopped,
    )
    from t2r_plugin.io.outputs import describe_os_error

    clear_stop()
    restore = install_stop_handlers()
    interrupted = False
    try:
        try:
            status = args.func(args)
        finally:
            # a stop whose exception was lost on the way, or that C code turned into another
            # error (numpy's imports raise an ImportError for it), still stops the command
            raise_if_stopped()
        return status
    except KeyboardInterrupt as err:  # Ctrl-C, SIGTERM, SIGHUP (errors.Interrupted)
        interrupted = argv is None
        if interrupted:
            # as the process's command: a further stop signal during shutdown must not change
            # the status (a caller of main(argv) keeps its handlers)
            ignore_stop_signals()
        # the atomic writers removed their temporary files while this unwound
        signum = getattr(err, 'signum', signal.SIGINT)
        name = getattr(err, 'signame', 'SIGINT')
        print(f't2r {args.command}: interrupted ({name})', file=sys.stderr)
        return 128 + int(signum)
    except (StackMismatchError, InvalidInputError, OSError, ValueError) as err:
        if os.environ.get('T2R_DEBUG'):  # keep the traceback when debugging
            raise
        # StackMismatchError is an ImportError, not an OSError; every OSError (a missing,
        # read-only or misplaced file or folder) names its path.
        text = describe_os_error(err) if isinstance(err, OSError) else str(err)
        print(f't2r {args.command}: error: {_one_line(text)}', file=sys.stderr)
        return 2
    finally:
        if not interrupted:
            restore()
            clear_stop()


def _one_line(text: str) -> str:
    """An error message on one line (its lines joined)."""
    return ' '.join(line.strip() for line in str(text).splitlines() if line.strip()) or 'error'
