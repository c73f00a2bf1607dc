"""A process whose vibration looks run in their worker process: prints the worker's pid,
then waits to be killed."""

import signal

from gap_tracking.config import FilterParams
from gap_tracking.estimation.vibration_tracker import DeferredLooks

looks = DeferredLooks(FilterParams(), 1e-3, 8, apart=True)
print(looks.worker.process.pid, flush=True)
signal.pause()  # until killed
