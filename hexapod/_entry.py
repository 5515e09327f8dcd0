"""The ``hexapod`` command's entry point: signals are handled before the CLI is imported.

From here on Ctrl-C and SIGTERM are deferred to safe points of start-up
(:mod:`hexapod._signals`) and then end the command in order (exit 130), so that an
interrupt at any moment after the interpreter has started gives one line, never a
traceback.
"""

import os
import sys


def main() -> int:
    # the command never renders with MuJoCo (the recordings draw the robot): skip loading
    # its OpenGL context (~0.1 s); an explicit MUJOCO_GL is left as it is
    os.environ.setdefault("MUJOCO_GL", "disable")
    # nor multi-threaded BLAS: its idle threads spin on the core the writer threads use
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        from hexapod import _signals

        _signals.defer()
        from hexapod import cli

        _signals.checkpoint()
    except KeyboardInterrupt:
        print("hexapod: error: interrupted", file=sys.stderr)
        return 130
    cli._IGNORE_AT_EXIT = True  # after the work (or an interrupt), signals are ignored
    code = cli.main()
    cli.exit_quickly()
    return code


if __name__ == "__main__":
    sys.exit(main())
