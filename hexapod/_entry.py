"""The ``hexapod`` command's entry point: signals are handled before the CLI is imported.

SIGTERM is turned into KeyboardInterrupt and a Ctrl-C while the command line module loads
is an orderly exit 130, so that an interrupt at any moment after the interpreter has
started gives one line, never a traceback.
"""

import signal
import sys


def _terminate(signum, frame):
    raise KeyboardInterrupt


def main() -> int:
    try:
        signal.signal(signal.SIGTERM, _terminate)
        from hexapod import cli
    except KeyboardInterrupt:
        print("hexapod: error: interrupted", file=sys.stderr)
        return 130
    cli._IGNORE_AT_EXIT = True  # after the work (or an interrupt), signals are ignored
    return cli.main()


if __name__ == "__main__":
    sys.exit(main())
