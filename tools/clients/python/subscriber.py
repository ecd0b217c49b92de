#!/usr/bin/env python3
"""Prints the fill events a canetwin twin publishes on the iceoryx2 bus (spec/bus.md).

Subscribes to ``canetwin/<instance>/fill`` (and with ``--drive`` to ``canetwin/<instance>/drive``), waits on
the ``fill`` event service with a WaitSet, drains the subscribers completely after every wake-up, and exits 0
after the run's END_OF_RUN marker. The payloads are ctypes mirrors of the Rust ``#[repr(C)]`` structs of
``crates/bus/src/payload.rs``; their sizes and offsets are checked when this module loads.

Exit status: 0 after END_OF_RUN, 1 on timeout, 2 on a setup error (iceoryx2 missing, a service that cannot
be opened), 130 on SIGINT/SIGTERM.
"""

import argparse
import ctypes
import json
import re
import struct
import sys
import time

# ---------------------------------------------------------------------------------------------------------
# Payloads: field for field the Rust structs (crates/bus/src/payload.rs), no implicit padding.

FLAG_COUNTING_ACTIVE = 1
FLAG_END_OF_RUN = 2
FLAG_REALTIME = 4
NO_BAR = 0xFFFF_FFFF

# Event ids on the event services (crates/bus/src/service.rs, `event_id`).
EVENT_SAMPLE = 1
EVENT_END_ACK = 2
EVENT_NOTIFIER_DEAD = 3

# QoS of the fill and drive services (crates/bus/src/service.rs, `Stream::qos`): whichever process creates a
# service fixes these, so this client creates it with exactly the twin's and the monitor's settings.
QOS_BUFFER = 4096
QOS_HISTORY = 64
QOS_MAX_PUBLISHERS = 1
QOS_MAX_SUBSCRIBERS = 8
QOS_MAX_BORROWED = 2
EVENT_MAX_NOTIFIERS = 16
EVENT_MAX_LISTENERS = 16


class FillEvent(ctypes.Structure):
    """``FillEvent`` (56 bytes): a counted rake bar, or with END_OF_RUN the end-of-run marker."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("run_id", ctypes.c_uint64),
        ("sim_time_ns", ctypes.c_uint64),
        ("mono_send_ns", ctypes.c_uint64),
        ("bar_index", ctypes.c_uint32),
        ("bar_pass", ctypes.c_uint32),
        ("count", ctypes.c_uint32),
        ("box_remaining", ctypes.c_uint32),
        ("chain_speed_mps", ctypes.c_float),
        ("flags", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name("FillEvent")]`: iceoryx2.get_type_name() uses this for the service."""
        return "FillEvent"


class DriveSample(ctypes.Structure):
    """``DriveSample`` (64 bytes): one control period of the drive, or with END_OF_RUN the marker."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("run_id", ctypes.c_uint64),
        ("sim_time_ns", ctypes.c_uint64),
        ("mono_send_ns", ctypes.c_uint64),
        ("setpoint_rpm", ctypes.c_float),
        ("estimated_rpm", ctypes.c_float),
        ("true_rpm", ctypes.c_float),
        ("pressure_pa", ctypes.c_float),
        ("valve_command", ctypes.c_float),
        ("load_torque_nm", ctypes.c_float),
        ("ground_speed_mps", ctypes.c_float),
        ("flags", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        """The Rust `#[type_name("DriveSample")]`."""
        return "DriveSample"


# (offset, size) of every field, as the Rust layout test (payload.rs) asserts them.
LAYOUTS = {
    FillEvent: (56, [("seq", 0, 8), ("run_id", 8, 8), ("sim_time_ns", 16, 8), ("mono_send_ns", 24, 8),
                     ("bar_index", 32, 4), ("bar_pass", 36, 4), ("count", 40, 4), ("box_remaining", 44, 4),
                     ("chain_speed_mps", 48, 4), ("flags", 52, 4)]),
    DriveSample: (64, [("seq", 0, 8), ("run_id", 8, 8), ("sim_time_ns", 16, 8), ("mono_send_ns", 24, 8),
                       ("setpoint_rpm", 32, 4), ("estimated_rpm", 36, 4), ("true_rpm", 40, 4),
                       ("pressure_pa", 44, 4), ("valve_command", 48, 4), ("load_torque_nm", 52, 4),
                       ("ground_speed_mps", 56, 4), ("flags", 60, 4)]),
}


def check_layouts() -> None:
    """Fails loudly if a mirror differs from the Rust layout (a wrong struct could pad to the right size)."""
    for t, (size, fields) in LAYOUTS.items():
        assert [f[0] for f in t._fields_] == [f[0] for f in fields], f"{t.__name__}: field order"
        end = 0
        for name, offset, nbytes in fields:
            desc = getattr(t, name)
            assert desc.offset == offset == end, f"{t.__name__}.{name}: offset {desc.offset}, expected {offset}"
            assert desc.size == nbytes, f"{t.__name__}.{name}: size {desc.size}, expected {nbytes}"
            end += nbytes
        assert end == size, f"{t.__name__}: fields cover {end} of {size} bytes"
        assert ctypes.sizeof(t) == size, f"{t.__name__}: sizeof {ctypes.sizeof(t)}, expected {size}"
        assert ctypes.alignment(t) == 8, f"{t.__name__}: alignment {ctypes.alignment(t)}, expected 8"


check_layouts()

# ---------------------------------------------------------------------------------------------------------
# Output


def f32(x: float) -> float:
    """The shortest decimal that reads back as the same f32 (0.3 rather than 0.30000001192092896)."""
    if x != x or x in (float("inf"), float("-inf")):
        return x
    want = struct.pack("<f", x)
    for digits in range(6, 10):
        y = float(f"{x:.{digits}g}")
        if struct.pack("<f", y) == want:
            return y
    return x


def fill_record(e: FillEvent) -> dict:
    """The JSON object of a fill event."""
    return {
        "seq": e.seq,
        "run_id": e.run_id,
        "sim_time_s": e.sim_time_ns / 1e9,
        "bar_index": e.bar_index,
        "bar_pass": e.bar_pass,
        "count": e.count,
        "box_remaining": e.box_remaining,
        "chain_speed_mps": f32(e.chain_speed_mps),
        "flags": e.flags,
    }


def drive_record(d: DriveSample) -> dict:
    """The JSON object of a drive sample (tagged, so that it cannot be mistaken for a fill event)."""
    r = {"stream": "drive", "seq": d.seq, "run_id": d.run_id, "sim_time_s": d.sim_time_ns / 1e9}
    for name in ("setpoint_rpm", "estimated_rpm", "true_rpm", "pressure_pa", "valve_command", "load_torque_nm",
                 "ground_speed_mps"):
        v = f32(getattr(d, name))
        r[name] = None if v != v else v  # NaN (pressure with the chain imposed) is not JSON
    r["flags"] = d.flags
    return r


def fill_text(e: FillEvent) -> str:
    """A human-readable line for a fill event."""
    if e.flags & FLAG_END_OF_RUN:
        return (f"#{e.seq} run {e.run_id:016x} t {e.sim_time_ns / 1e9:.3f} s END_OF_RUN: {e.bar_pass} bars, "
                f"box {e.box_remaining}")
    return (f"#{e.seq} run {e.run_id:016x} t {e.sim_time_ns / 1e9:.3f} s bar {e.bar_index} pass {e.bar_pass} "
            f"count {e.count} box {e.box_remaining} chain {f32(e.chain_speed_mps)} m/s flags {e.flags:#x}")


def drive_text(d: DriveSample) -> str:
    """A human-readable line for a drive sample."""
    return (f"drive #{d.seq} t {d.sim_time_ns / 1e9:.3f} s setpoint {f32(d.setpoint_rpm)} rpm "
            f"estimated {f32(d.estimated_rpm)} rpm valve {f32(d.valve_command)} flags {d.flags:#x}")


def log(msg: str) -> None:
    """Diagnostics go to stderr: with --json, stdout carries only the JSON lines."""
    print(f"subscriber: {msg}", file=sys.stderr, flush=True)


class SeqCheck:
    """Follows `seq` per run: a jump within one `run_id` is a loss."""

    def __init__(self, stream: str) -> None:
        self.stream = stream
        self.run_id = None
        self.last = 0
        self.lost = 0
        self.received = 0

    def see(self, run_id: int, seq: int) -> None:
        self.received += 1
        if run_id != self.run_id:
            if self.run_id is not None:
                log(f"{self.stream}: new run {run_id:016x} (was {self.run_id:016x})")
            if seq != 1:
                log(f"{self.stream}: joined run {run_id:016x} at seq {seq}")
            self.run_id = run_id
        elif seq != self.last + 1:
            gap = seq - self.last - 1
            self.lost += max(gap, 0)
            log(f"{self.stream}: seq {self.last} -> {seq}: {gap} messages lost")
        self.last = seq


# ---------------------------------------------------------------------------------------------------------
# The subscriber

INSTANCE_RE = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def take(subscriber, payload_type):
    """Receives one sample and copies its payload out of shared memory (releasing the sample at once:
    the service lets a subscriber borrow only a few), or returns None when the buffer is empty."""
    sample = subscriber.receive()
    if sample is None:
        return None
    try:
        return payload_type.from_buffer_copy(sample.payload().contents)
    finally:
        sample.delete()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", default="default", help="bus instance (canetwin/<instance>/fill)")
    ap.add_argument("--json", action="store_true", help="one JSON object per line on stdout")
    ap.add_argument("--timeout", type=float, default=None, metavar="S",
                    help="give up (exit 1) when no message arrives for S seconds (default: wait for ever)")
    ap.add_argument("--drive", action="store_true", help="also print the drive samples")
    ap.add_argument("--no-ack", action="store_true",
                    help="do not acknowledge the END_OF_RUN marker (END_ACK) to the twin")
    args = ap.parse_args()
    if not INSTANCE_RE.match(args.instance):
        log(f"bad instance name {args.instance!r}: 1 to 64 of A-Z a-z 0-9 _ - .")
        return 2
    if args.timeout is not None and not args.timeout > 0:
        log("--timeout must be positive")
        return 2

    try:
        import iceoryx2 as iox2
    except ImportError as e:
        log(f"cannot import iceoryx2 ({e}): install it with `python3 -m pip install iceoryx2==0.10.0`")
        return 2

    # Like the Rust side: no warning about running on the built-in default config; IOX2_LOG_LEVEL overrides.
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    ipc = iox2.ServiceType.Ipc
    prefix = f"canetwin/{args.instance}"

    def pubsub(node, stream, payload_type):
        return (node.service_builder(iox2.ServiceName.new(f"{prefix}/{stream}"))
                .publish_subscribe(payload_type)
                .enable_safe_overflow(True)
                .subscriber_max_buffer_size(QOS_BUFFER)
                .history_size(QOS_HISTORY)
                .max_publishers(QOS_MAX_PUBLISHERS)
                .max_subscribers(QOS_MAX_SUBSCRIBERS)
                .subscriber_max_borrowed_samples(QOS_MAX_BORROWED)
                .open_or_create())

    try:
        node = (iox2.NodeBuilder.new()
                .name(iox2.NodeName.new(f"canetwin-pyclient/{args.instance}"))
                .create(ipc))
        fill_service = pubsub(node, "fill", FillEvent)
        fill_sub = fill_service.subscriber_builder().buffer_size(QOS_BUFFER).history_request(QOS_HISTORY).create()
        event_service = (node.service_builder(iox2.ServiceName.new(f"{prefix}/fill"))
                         .event()
                         .max_notifiers(EVENT_MAX_NOTIFIERS)
                         .max_listeners(EVENT_MAX_LISTENERS)
                         .notifier_dead_event(iox2.EventId.new(EVENT_NOTIFIER_DEAD))
                         .open_or_create())
        listener = event_service.listener_builder().create()
        notifier = None if args.no_ack else event_service.notifier_builder().create()
        drive_sub = None
        if args.drive:
            drive_service = pubsub(node, "drive", DriveSample)
            drive_sub = (drive_service.subscriber_builder().buffer_size(QOS_BUFFER)
                         .history_request(QOS_HISTORY).create())
        waitset = iox2.WaitSetBuilder.new().create(ipc)
        guard = waitset.attach_notification(listener)  # noqa: F841 (detaches when dropped)
    except Exception as e:  # the iceoryx2 errors are plain Exception subclasses
        log(f"cannot open the bus on `{prefix}`: {type(e).__name__}: {e}")
        return 2

    out = sys.stdout
    fills = SeqCheck("fill")
    drives = SeqCheck("drive")
    last_message = time.monotonic()
    end = None

    def emit(line: str) -> None:
        out.write(line)
        out.write("\n")

    def drain_drive() -> int:
        n = 0
        while drive_sub is not None:
            d = take(drive_sub, DriveSample)
            if d is None:
                break
            n += 1
            drives.see(d.run_id, d.seq)
            emit(json.dumps(drive_record(d)) if args.json else drive_text(d))
        return n

    try:
        while end is None:
            # Wake on a fill notification, or at the latest when the timeout runs out (a tick when the
            # drive stream, which has no event service, must be drained too).
            wait_s = 0.05 if drive_sub is not None else 1.0
            if args.timeout is not None:
                wait_s = min(wait_s, max(args.timeout - (time.monotonic() - last_message), 0.001))
            _, result = waitset.wait_and_process_with_timeout(iox2.Duration.from_secs_f64(wait_s))
            if result in (iox2.WaitSetRunResult.Interrupt, iox2.WaitSetRunResult.TerminationRequest):
                # iceoryx2 0.10 reports SIGTERM as Interrupt too.
                log("interrupted (SIGINT/SIGTERM)")
                return 130
            # Notifications coalesce: consume them all, then drain the subscribers completely.
            for activation in listener.try_wait():
                if activation.id.as_value == EVENT_NOTIFIER_DEAD:
                    log("a notifier on the fill service died (the twin's node was cleaned up)")
            got = drain_drive()
            while True:
                e = take(fill_sub, FillEvent)
                if e is None:
                    break
                got += 1
                fills.see(e.run_id, e.seq)
                emit(json.dumps(fill_record(e)) if args.json else fill_text(e))
                if e.flags & FLAG_END_OF_RUN:
                    end = e
                    break
            if end is not None:
                drain_drive()  # the twin sends the drive marker before the fill marker
            out.flush()
            now = time.monotonic()
            if got:
                last_message = now
            elif args.timeout is not None and now - last_message >= args.timeout:
                streams = "fill, drive" if drive_sub is not None else "fill"
                log(f"timeout: no message on `{prefix}` ({streams}) for {args.timeout:g} s "
                    f"({fills.received} fill events so far, no END_OF_RUN)")
                return 1
    except BrokenPipeError:
        return 0
    except Exception as e:  # ReceiveError, WaitSetRunError, ListenerWaitError, ...
        log(f"bus error on `{prefix}`: {type(e).__name__}: {e}")
        return 2

    if notifier is not None:
        try:
            notifier.notify_with_custom_event_id(iox2.EventId.new(EVENT_END_ACK))
        except Exception as e:
            log(f"cannot acknowledge END_OF_RUN: {type(e).__name__}: {e}")
    lost = fills.lost + drives.lost
    log(f"END_OF_RUN of run {end.run_id:016x}: {end.bar_pass} bars; received {fills.received} fill messages"
        + (f", {drives.received} drive messages" if drive_sub is not None else "")
        + (f"; {lost} messages LOST" if lost else ", none lost"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
