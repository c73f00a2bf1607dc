"""Run the command in argv without CAP_SYS_NICE, as on a machine that allows no SCHED_FIFO."""

import ctypes
import os
import sys

# Drop CAP_SYS_NICE from the bounding set: what follows, root or not, may not use
# SCHED_FIFO (the rtprio limit is 0 here), as on a machine that does not allow it.
if ctypes.CDLL(None, use_errno=True).prctl(24, 23, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
    sys.exit("cannot drop CAP_SYS_NICE")
os.execv(sys.executable, [sys.executable, *sys.argv[1:]])
