"""The runner floor: one run (:mod:`.run`), the output policy (:mod:`.outputs`) and the executor
that every many-run command shares (:mod:`.executor`, imported on demand)."""

from minisim.runner.outputs import OutputError
from minisim.runner.run import Run, RunOutput, RunSpec, check, execute, execute_row

__all__ = ["OutputError", "Run", "RunOutput", "RunSpec", "check", "execute", "execute_row"]
