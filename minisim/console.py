"""The ``minisim`` console script and ``python -m minisim``: the command line, with Ctrl-C
during start-up (while the command's modules are imported) an interruption like any other:
exit status 130 and one line, no traceback."""

from __future__ import annotations

import sys


def main() -> int:
    try:
        from minisim.cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return cli_main()
