"""The vibration looks' worker process: the tracker fed from the shared-memory ring
(``look_worker``, the estimator's side, says how the two talk), its events posted back.

``python -m gap_tracking.estimation.look_process SOCKET_FD MEMFD``, started by
``look_worker.LookWorker``.
"""

from __future__ import annotations

import math
import os
import pickle
import select
import socket
import sys
import time

from gap_tracking.estimation.look_worker import (DONE, EPOCH, EVENT, EVENTS, EVENTS_AT, FED,
                                                 FRAME, FRAMES_AT, POLL_S, POSTED, RING, STOP,
                                                 TAKEN, WORKER_FIFO_PRIORITY, WORKER_NICE,
                                                 Shared, done_word)
from gap_tracking.estimation.vibration_tracker import Change, tracker_for, warm_up


def _yield_to_the_frame_path() -> None:
    """Below the frame path, above the rest: behind a SCHED_FIFO tracker (it inherits
    that) SCHED_FIFO at priority ``WORKER_FIFO_PRIORITY``, the lowest (a normal process
    would starve behind the graph's real-time threads and make the frame path wait at
    k + D); else nice ``WORKER_NICE``."""
    try:
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(WORKER_FIFO_PRIORITY))
            return
    except (AttributeError, OSError):
        pass
    try:
        os.nice(WORKER_NICE - os.nice(0))
    except OSError:
        pass


def _read(sock: socket.socket, n: int) -> bytes:
    """Exactly ``n`` bytes (EOF before: the estimator has gone)."""
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise SystemExit(0)
        data += chunk
    return data


def serve(sock: socket.socket, shared: Shared) -> None:
    """The worker: the tracker of the parameters sent, fed from the ring, its events
    posted, until the socket closes or ``stop`` is set."""
    _yield_to_the_frame_path()
    tracker = tracker_for(*pickle.loads(_read(sock, int.from_bytes(_read(sock, 8), "little"))))
    warm_up(tracker)
    sock.sendall(b"ready")
    codes = {Change.FOUND: 0, Change.REFINED: 1, Change.LOST: 2}
    m = shared.map
    epoch, nxt, posted = 0, 0, 0
    while not shared.get(STOP):
        if shared.get(EPOCH) != epoch:  # the estimator started over
            epoch, nxt = shared.get(EPOCH), 0
            tracker.reset()
        taken = False
        while nxt <= shared.get(FED) and shared.get(EPOCH) == epoch:
            e, frame, stamp, measured_mm, head_mm = FRAME.unpack_from(
                m, FRAMES_AT + (nxt % RING) * FRAME.size)
            if e != epoch or frame != nxt:
                break  # not written yet (or a new epoch's): look again
            for ev in tracker.feed(measured_mm, stamp, head_mm):
                while posted - shared.get(TAKEN) >= EVENTS and not shared.get(STOP):
                    time.sleep(POLL_S)  # the ring is full of events not yet read
                mode = ev.mode
                numbers = (mode.hz, mode.amplitude_mm, mode.trend_mm, mode.trend_rate_mm_s,
                           mode.o1_mm, mode.o2_mm, mode.snr, mode.noise_mm) \
                    if mode is not None else (math.nan,) * 8
                EVENT.pack_into(m, EVENTS_AT + (posted % EVENTS) * EVENT.size, epoch,
                                ev.frame, ev.stamp_ns, codes[ev.change], ev.head_mm, *numbers)
                posted += 1
                shared.put(POSTED, posted)
            shared.put(DONE, done_word(epoch, nxt))
            nxt += 1
            taken = True
        if not taken and select.select([sock], [], [], POLL_S)[0]:
            if not sock.recv(1):
                return  # the estimator has closed the socket, or has gone


if __name__ == "__main__":
    try:
        serve(socket.socket(fileno=int(sys.argv[1])), Shared(int(sys.argv[2])))
    except KeyboardInterrupt:  # SIGINT to its node process's group: a stop, not a fault
        pass
