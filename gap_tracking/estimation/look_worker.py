"""The vibration looks' worker process and the shared memory the frame path talks to it by.

The frame path makes no system call for it: a frame is a row written into a
ring in shared memory, the worker's progress and its events are read from
there. The worker polls the ring every ``POLL_S`` (it sleeps on its socket to
the estimator, so it also sees at once when the estimator closes it or dies),
gives way to the frame path (``_yield_to_the_frame_path``) and runs its
numerical libraries on one thread. A pipe message per frame instead cost the
frame path 20-75 us a frame (p99 0.2-0.3 ms) on a 2-core VM: waking another
process is a cross-core interrupt.

Layout (one memfd, little-endian records): a header of int64 words (the
estimator's ``fed``, ``taken``, ``epoch``, ``stop`` on one cache line, the worker's
``done``, ``posted`` on the next), the frames ring (``RING`` records: epoch,
frame, stamp; mm, head mm), the events ring (``EVENTS`` records: epoch, frame,
stamp, change; head and the mode's eight numbers). ``done`` is
``epoch << 40 | (frame + 1)``, one aligned 64-bit store, never read torn. A row
is written before the counter that publishes it; x86's stores stay in order,
and the reader also checks each row's own epoch and frame.
"""

from __future__ import annotations

import mmap
import os
import pickle
import socket
import struct
import subprocess
import sys
import time

WORKER_MODULE = "gap_tracking.estimation.look_process"  # the worker's side
POLL_S = 5e-4  # the worker looks for new frames this often
WORKER_NICE = 5  # it gives way to the frame path when both want a core
WORKER_FIFO_PRIORITY = 1  # ... behind a real-time tracker
RING = 4096  # frames the ring holds (the worker may be this far behind)
EVENTS = 256  # events the ring holds
# The worker's numerical libraries on one thread: a BLAS thread of its own on the other
# core would take it from the frame path in the middle of a look.
ONE_THREAD = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                     "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")}
# The header: what the estimator writes (fed, taken, epoch, stop) on one cache line, what
# the worker writes (done, posted) on the next.
FED, TAKEN, EPOCH, STOP, DONE, POSTED = 0, 8, 16, 24, 64, 72
WORD = struct.Struct("<q")
FRAME = struct.Struct("<qqqdd")  # epoch, frame, stamp ns, mm, head mm
EVENT = struct.Struct("<qqqqddddddddd")  # epoch, frame, stamp, change, head, the mode's 8
CHANGES = ("found", "refined", "lost")  # an event's change, by its code
FRAMES_AT = 128
EVENTS_AT = FRAMES_AT + RING * FRAME.size
SIZE = EVENTS_AT + EVENTS * EVENT.size


class Shared:
    """The header and both rings over one shared mapping."""

    def __init__(self, fd: int) -> None:
        self.map = mmap.mmap(fd, SIZE)

    def get(self, at: int) -> int:
        """A header word."""
        return WORD.unpack_from(self.map, at)[0]

    def put(self, at: int, value: int) -> None:
        """Set a header word."""
        WORD.pack_into(self.map, at, value)


def done_word(epoch: int, frame: int) -> int:
    """``done`` for ``frame`` of ``epoch`` taken."""
    return (epoch << 40) | (frame + 1)


class LookWorker:
    """The estimator's side: starts the worker, hands it frames, reads back its progress
    and events (``(epoch, frame, stamp, change, head, mode numbers)``)."""

    def __init__(self, params, period_s: float) -> None:
        fd = os.memfd_create("gap-tracking-looks")
        os.ftruncate(fd, SIZE)
        self.shared = Shared(fd)
        self.shared.put(FED, -1)  # no frame yet (the mapping starts as zeros)
        ours, theirs = socket.socketpair()
        # A fresh interpreter (no DDS or compiled threads forked); it ends when the
        # socket closes, with this process at the latest.
        self.process = subprocess.Popen(
            [sys.executable, "-m", WORKER_MODULE, str(theirs.fileno()), str(fd)],
            pass_fds=(theirs.fileno(), fd), stdin=subprocess.DEVNULL,
            env={**os.environ, **ONE_THREAD})
        theirs.close()
        os.close(fd)
        self.sock = ours
        spec = pickle.dumps((params, period_s))
        ours.sendall(len(spec).to_bytes(8, "little") + spec)
        if ours.recv(16) != b"ready":  # its imports and first looks done before a frame
            raise RuntimeError("the vibration looks' worker process did not start")
        self.epoch = 0
        self.taken = 0  # events read

    def push(self, frame: int, measured_mm: float, stamp_ns: int, head_mm: float) -> None:
        """Hand one frame over (the row, then the counter that publishes it)."""
        s = self.shared
        FRAME.pack_into(s.map, FRAMES_AT + (frame % RING) * FRAME.size, self.epoch, frame,
                        stamp_ns, measured_mm, head_mm)
        s.put(FED, frame)

    def behind(self, frame: int) -> None:
        """Wait, if need be, until the ring has room for ``frame``."""
        if frame - self.done() >= RING:
            self.wait(frame - RING)

    def done(self) -> int:
        """The last frame of this epoch the worker has taken (-1: none)."""
        word = self.shared.get(DONE)
        return (word & ((1 << 40) - 1)) - 1 if word >> 40 == self.epoch else -1

    def events(self) -> list[tuple]:
        """The events posted since the last call, of this epoch."""
        s, out = self.shared, []
        posted = s.get(POSTED)
        if self.taken == posted:
            return out
        while self.taken < posted:
            epoch, frame, stamp, change, *numbers = EVENT.unpack_from(
                s.map, EVENTS_AT + (self.taken % EVENTS) * EVENT.size)
            if epoch == self.epoch:
                out.append((frame, stamp, CHANGES[change], *numbers))
            self.taken += 1
        s.put(TAKEN, self.taken)  # the worker may post over what has been read
        return out

    def wait(self, frame: int) -> None:
        """Until the worker has taken ``frame`` (it is behind)."""
        while self.done() < frame:
            if self.process.poll() is not None:
                raise RuntimeError("the vibration looks' worker process has ended")
            time.sleep(1e-4)

    def reset(self) -> None:
        """A new epoch: frames from 0 again; what the worker still posts of the old one
        is ignored."""
        self.epoch += 1
        self.shared.put(FED, -1)
        self.shared.put(EPOCH, self.epoch)

    def close(self) -> None:
        """End the worker."""
        self.shared.put(STOP, 1)
        self.sock.close()
        try:
            self.process.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
