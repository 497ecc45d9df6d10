"""Capture the device's telemetry into a hardware run folder, keeping every byte received.

    python -m twin.capture --port /dev/ttyACM0 --out runs/hw1 --duration 20 --start --profile regular
    python -m twin.capture --port /dev/pts/3 --out runs/hw2              # listen until the run ends
    python -m twin.capture --from-raw runs/hw2.cap --out runs/hw2        # convert a capture again

While capturing, every chunk of bytes the port gives is appended to the raw
capture file (``OUT.cap`` by default) the moment it arrives, one write per
chunk, so a killed process or a pulled cable loses nothing that was received;
the file is fsync'ed every second. A progress line shows the frames, their
rate, bad frames (CRC or framing), frames lost (gaps in the seq numbers) and
time jumps. At the end the raw file is decoded again, from disk, into the run
folder (twin.runfolder.hwrun), and moved into it as raw.cap; meta.json lists every
fault seen.

--duration counts device seconds (the tick counter), which on the rig are
wall seconds; with the virtual device's --speed they pass faster. A device
whose ticks stall still ends it: after --duration plus --idle-timeout of wall
time. Without it, the capture ends when the profile ends (ST_DONE), on
Ctrl-C, when the device goes silent (no valid frame for --idle-timeout
seconds: bytes that never decode into a frame are silence too, and the line
says how many came), or when the port disconnects.

--reconnect [SECONDS] (default 30): on a disconnect, wait for the same port
path to come back (a loose cable, a board re-enumerating under its udev
name), check that the device's seq and tick carry on, and go on writing the
same raw file and run folder; meta.json's capture.reconnects lists each gap
(port down, device time lost, frames lost). If the port does not come back
within the wait, or the device restarted meanwhile, the capture ends as a
cut-short one.

Exit status: 0 done, 1 the device refused or did not answer, 2 bad input,
3 cut short (disconnect, silence, or a device restarted during a reconnect):
the run folder then holds every frame received up to the last good one.

The raw capture file's format and how damage is read back: twin/hardware/capfile.py.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from twin.sensor import imu_config
from twin.runfolder import hwrun, runs
from twin.hardware import protocol as P
from twin.cli import Parser, seed as seed_arg
from twin.output import claim_folder
from twin.errors import InputError
from twin.hardware.link import DEFAULT_RETRIES, DEFAULT_TIMEOUT_S, DeviceClient, DeviceRefused, LinkError, open_port
from twin.hardware.capfile import DIR_RX, DIR_TX, DamagedSpan, RawWriter, read_capture
from twin.hardware.linkstats import LinkStats, MAX_FAULT_EVENTS, analyse, estimate_drift_ppm, notes
from twin.hardware.reconnect import RECONNECT_DEFAULT_S, Resync, reconnect_gaps, wait_for_port

EXIT_DEVICE = 1
EXIT_CUT_SHORT = 3


# ---- the run folder -----------------------------------------------------------------------------

def build_run(stats: LinkStats, header: dict, records: list, tail_bytes: int, cut_bytes: int, profile=None,
              imu_params: imu_config.ImuParams | None = None, axis: str = "pitch", T_BS: np.ndarray | None = None,
              drift_limit_ppm: float = 1000.0, damaged: list[DamagedSpan] | None = None,
              raw_format: str = "TWINCAP2"):
    """The run folder's content from an analysed capture: (meta, trace, telemetry, imu_log, profile columns).

    damaged: the spans of the capture file that read_capture skipped, each a "damaged_span" fault.
    """
    rate = stats.control_rate_hz
    rows = stats.rows
    cols = list(zip(*rows)) if rows else [()] * 14
    seq, tick_raw, tick, step, enc, cmd = (np.asarray(c, dtype=float) for c in cols[:6])
    counts = np.asarray(cols[6:12], dtype=np.int64).T.reshape(-1, 6)
    status = np.asarray(cols[12], dtype=np.int64)
    host_ns = np.asarray(cols[13], dtype=np.int64)
    info = stats.info
    time_s = tick / rate
    bits = info.encoder_bits if info is not None else 14
    step_index = np.where(step == 0xFFFF, np.nan, step)
    trace = {"time_s": time_s, "step_index": step_index, "encoder_rad": hwrun.encoder_rad(enc.astype(np.int64), bits),
             "command": cmd}
    profile_columns = None
    if profile is not None:
        table32 = np.asarray(profile.angle_rad, dtype=np.float32).astype(float)
        valid = np.isfinite(step_index) & (step_index < len(table32))
        target = np.full(len(time_s), np.nan)
        target[valid] = table32[step_index[valid].astype(int)]
        trace["target_rad"] = target
        trace["reference_rad"] = np.interp(time_s, profile.time_s, profile.angle_rad, left=np.nan, right=np.nan)
        profile_columns = profile.columns()
    telemetry = {"seq": seq.astype(np.int64), "tick": tick_raw.astype(np.int64), "time_s": time_s,
                 "step_index": step.astype(np.int64), "encoder_count": enc.astype(np.int64), "command": cmd,
                 **{f"{n}_count": counts[:, i] for i, n in enumerate(("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"))},
                 "status": status, "host_time_ns": host_ns}

    params = imu_params if imu_params is not None else imu_config.load_imu()
    if info is not None:
        params = dataclasses.replace(params, gyro_range_dps=info.gyro_range_dps, accel_range_g=info.accel_range_g,
                                         odr_hz=float(info.odr_hz), gyro_bandwidth_hz=float(info.gyro_bandwidth_hz),
                                         accel_bandwidth_hz=float(info.odr_hz) / max(info.accel_bandwidth_divisor, 1))
    fresh = (status & P.ST_IMU_FRESH).astype(bool) & ~(status & P.ST_IMU_ERROR).astype(bool)
    imu_log = None
    if fresh.any():
        ranges = np.array([P.status_ranges(int(s)) for s in status[fresh]])
        full = params.full_scale_counts
        scale = np.column_stack([np.radians(ranges[:, 0]) / full] * 3 + [ranges[:, 1] * imu_config.STANDARD_GRAVITY_M_S2 / full] * 3)
        raw = counts[fresh]
        imu_log = hwrun.ImuLog(np.rint(time_s[fresh] * 1e9).astype(np.int64), raw * scale, raw, params,
                               T_BS if T_BS is not None else np.eye(4))

    time_scale = float(info.time_scale) if info is not None and info.time_scale > 0 else 1.0
    drift = estimate_drift_ppm((host_ns - host_ns[0]) / 1e9, (tick - tick[0]) / rate / time_scale) if rows else None
    if drift is not None and abs(drift) > drift_limit_ppm:
        stats._fault("clock_drift", int(host_ns[-1]), drift_ppm=round(drift, 1), limit_ppm=drift_limit_ppm)
    end_notes = notes(records)
    end = end_notes.get("end", "unknown (no end note: the capture process was killed?)")
    if tail_bytes or cut_bytes:
        stats._fault("truncated_frame", int(host_ns[-1]) if rows else 0, bytes=tail_bytes + cut_bytes)
    damaged = damaged or []
    for span in damaged:  # host_time_s: where the last good record before the span was written
        t_ns = span.after_host_time_ns if span.after_host_time_ns is not None else (stats.first_host_ns or 0)
        stats._fault("damaged_span", t_ns, start_byte=span.start_byte, end_byte=span.end_byte, bytes=span.bytes,
                     records_lost=span.records_lost)
    if end == "disconnected":
        stats._fault("disconnect", int(host_ns[-1]) if rows else 0, detail=end_notes.get("detail", ""),
                     last_good_seq=int(seq[-1]) if rows else None)
    started = header.get("started_utc")
    capture = {
        "raw_file": "raw.cap",
        "port": header.get("port"),
        "started_utc": started,
        "duration_requested_s": header.get("duration_s"),
        "device_duration_s": round((tick[-1] - tick[0]) / rate + (stats.decimation or 0) / rate, 6) if rows else 0.0,
        "host_duration_s": round((host_ns[-1] - host_ns[0]) / 1e9, 6) if rows else 0.0,
        "end": end,
        "frames": stats.frames,
        "telemetry_frames": len(rows),
        "other_frames": stats.other_frames,
        "trimmed_frames": stats.trimmed,
        "bad_frames": stats.bad_total,
        "bad_frames_by_kind": dict(stats.bad_frames),
        "sync_errors": stats.sync_errors,
        "lost_frames": stats.lost_frames,
        "duplicate_frames": stats.duplicates,
        "seq_restarts": stats.seq_restarts,
        "time_jumps": stats.time_jumps,
        "device_overflows": stats.device_overflows,
        "truncated_tail_bytes": tail_bytes + cut_bytes,
        "raw_format": raw_format,
        # The capture file's bytes that held no record that checks (each span listed in faults, "damaged_span").
        "damaged_spans": len(damaged),
        "damaged_bytes": sum(span.bytes for span in damaged),
        "damaged_records_lost": sum(span.records_lost for span in damaged),
        # time_s = corrected tick / rate: the controller's cycle clock, the twin's (twin/runfolder/runs.py).
        "clock": {"drift_ppm": None if drift is None else round(drift, 1), "time_scale": time_scale,
                  "drift_limit_ppm": drift_limit_ppm, "time_base": runs.TIME_BASE_DEVICE_CYCLES},
        "retries": end_notes.get("retries"),
        "reconnects": reconnect_gaps(stats, records),  # capture --reconnect's gaps (also "reconnect" faults)
        "last_good_seq": int(seq[-1]) if rows else None,
        "imu_samples": int(fresh.sum()),
    }
    meta = {
        "source": "hardware",
        "axis": axis,
        "profile": header.get("profile"),
        "seed": header.get("seed"),
        # The uploaded table's length (a twin run of the same profile needs it; the trace runs on past it by the slip).
        "duration_s": float(profile.duration_s) if profile is not None else None,
        "control_rate_hz": rate,
        "trace_rate_hz": rate // stats.decimation if stats.decimation else None,
        "device": info._asdict() if info is not None else None,
        "capture": capture,
        "fault_counts": dict(stats.fault_counts),
        "faults": stats.faults,
        "faults_listed_max": MAX_FAULT_EVENTS,
        "imu": {"params": dataclasses.asdict(params) if imu_log is not None else None},
        **runs.provenance(),
    }
    label = synthetic_label(info, header.get("label_synthetic"))
    if label is not None:
        meta["synthetic"] = label
    return meta, trace, telemetry, imu_log, profile_columns


def synthetic_label(info: P.Info | None, text: str | None) -> dict | None:
    """meta.json's "synthetic" entry of a capture, or None for a real rig.

    A virtual device says what it is in its INFO reply (device_kind
    DEVICE_VIRTUAL), so its captures are labelled whatever the user typed;
    --label-synthetic TEXT adds what INFO cannot carry (the perturbations the
    device was started with), and labels a capture whose INFO was lost.
    """
    virtual = info is not None and info.device_kind == P.DEVICE_VIRTUAL
    if not virtual and not text:
        return None
    label = {"note": "SYNTHETIC: captured from the virtual device (twin/hardware/virtual_device.py: the twin behind a pty), "
                     "not from the rig" if virtual else "SYNTHETIC: labelled so by --label-synthetic, not a real rig's log",
             "device": "virtual device (INFO device_kind DEVICE_VIRTUAL)" if virtual else "unknown (no INFO)"}
    if text:
        try:
            detail = json.loads(text)
        except ValueError:
            detail = text
        label["perturbations" if isinstance(detail, dict) else "label"] = detail
    return label


def convert(raw_path: str | Path, out: str | Path, duration_s: float | None = None, profile=None,
            imu_params_path=None, mount_path=None, axis: str | None = None, drift_limit_ppm: float = 1000.0,
            label_synthetic: str | None = None):
    """Decode a capture file into a run folder; returns (meta, stats).

    label_synthetic: --label-synthetic's text, in place of the one the capture's header holds.
    """
    raw = read_capture(raw_path)
    header, records, cut = raw.header, raw.records, raw.cut_bytes
    if label_synthetic is not None:
        header = {**header, "label_synthetic": label_synthetic}
    stats, tail = analyse(header, records, duration_s, breaks={span.next_record for span in raw.damaged})
    axis = axis or header.get("axis") or "pitch"
    meta, trace, telemetry, imu_log, profile_columns = build_run(
        stats, header, records, tail, cut, profile=profile, imu_params=imu_config.load_imu(imu_params_path), axis=axis,
        T_BS=hwrun.nominal_T_BS(axis, mount_path), drift_limit_ppm=drift_limit_ppm, damaged=raw.damaged,
        raw_format=raw.format)
    hwrun.write_hardware_run(out, meta, trace, profile_columns, telemetry, imu_log, copy_files={"raw.cap": Path(raw_path)})
    return meta, stats


# ---- command line -------------------------------------------------------------------------------

def parse_args(argv):
    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", default=None, help="device path (/dev/ttyACM0, a pty) or pyserial URL")
    parser.add_argument("--out", required=True, help="run folder to write")
    parser.add_argument("--duration", type=float, default=None, help="device seconds of telemetry to keep (default: until the run ends)")
    parser.add_argument("--start", action="store_true", help="send START (and STOP at the end) instead of only listening")
    parser.add_argument("--loop", action="store_true", help="with --start: loop the profile")
    parser.add_argument("--profile", default=None, help="the profile uploaded (as for python -m twin.upload), for reference_rad, target_rad and profile.csv")
    parser.add_argument("--axis", default="pitch", help="pitch or roll: the profile's axis and the IMU mounting (default pitch)")
    parser.add_argument("--profile-duration", type=float, default=None, help="seconds of a named profile (as upload's --duration)")
    parser.add_argument("--seed", type=seed_arg, default=0, help="seed of a named irregular profile (default 0)")
    parser.add_argument("--raw", default=None, help="raw capture file (default OUT.cap beside the run folder)")
    parser.add_argument("--from-raw", default=None, help="convert this capture file instead of capturing")
    parser.add_argument("--idle-timeout", type=float, default=5.0, help="end when no valid frame arrives for this many seconds (default 5)")
    parser.add_argument("--reconnect", type=float, nargs="?", const=RECONNECT_DEFAULT_S, default=None, metavar="SECONDS",
                        help="on a disconnect, wait up to SECONDS (default %(const)g) for the port to come back, "
                             "and go on with the same run; without it a disconnect ends the capture")
    parser.add_argument("--drift-limit-ppm", type=float, default=1000.0, help="report a clock-drift fault beyond this (default 1000)")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help=f"seconds to wait for each reply (default {DEFAULT_TIMEOUT_S})")
    parser.add_argument("--retries", type=int, default=DEFAULT_RETRIES, help=f"resends of an unanswered command (default {DEFAULT_RETRIES})")
    parser.add_argument("--imu-params", default=None, help="MAX21100 TOML for the count scale and sensor.yaml (default assets/params/imu.toml)")
    parser.add_argument("--mount-params", default=None, help="mount TOML for T_BS (default assets/params/mount.toml)")
    parser.add_argument("--label-synthetic", default=None, metavar="TEXT",
                        help="label the run SYNTHETIC in meta.json with TEXT (a JSON object: its perturbations); "
                             "a virtual device's captures are labelled without it")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    return parser.parse_args(argv)


def _load_profile(a):
    if a.profile is None:
        return None
    from twin.sea.profile import build_profile

    return build_profile(a.profile, a.axis, a.profile_duration, a.seed)


class Progress:
    """The progress line: one updating line on a terminal, else a line every 5 s."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self._last_print = 0.0
        self._rate_mark = (time.monotonic(), 0)
        self.rate_hz = 0.0

    def show(self, stats: LinkStats, final: bool = False) -> None:
        now = time.monotonic()
        t0, n0 = self._rate_mark
        if now - t0 >= 1.0:
            self.rate_hz = (stats.telemetry_frames - n0) / (now - t0)
            self._rate_mark = (now, stats.telemetry_frames)
        if self.quiet or (not self.tty and not final and now - self._last_print < 5.0):
            return
        self._last_print = now
        line = (f"capture: {stats.device_span_s:7.2f} s  {stats.telemetry_frames} frames  {self.rate_hz:6.0f} /s  "
                f"crc/bad {stats.bad_total}  dropped {stats.lost_frames}  time jumps {stats.time_jumps}")
        if self.tty:
            print("\r" + line, end="\n" if final else "", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)


def check_args(a) -> None:
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0):
        raise InputError(f"--duration must be a positive number of seconds, got {a.duration}")
    if not a.idle_timeout > 0:
        raise InputError("--idle-timeout must be positive")
    if not a.timeout > 0 or a.retries < 0:
        raise InputError("--timeout must be positive and --retries not negative")
    if a.from_raw is None and a.port is None:
        raise InputError("give --port PORT to capture, or --from-raw FILE to convert")
    if a.loop and not a.start:
        raise InputError("--loop needs --start")
    if a.reconnect is not None and not (math.isfinite(a.reconnect) and a.reconnect > 0):
        raise InputError(f"--reconnect must be a positive number of seconds, got {a.reconnect}")


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    check_args(a)
    from twin.sea.ship import check_axis

    check_axis(a.axis)
    out = claim_folder(a.out, inputs=(a.from_raw,))  # before the port is touched
    prof = _load_profile(a)
    imu_config.load_imu(a.imu_params)  # refuse a bad file before touching the port
    if a.from_raw is not None:
        meta, stats = convert(a.from_raw, out, a.duration, prof, a.imu_params, a.mount_params, a.axis, a.drift_limit_ppm,
                              a.label_synthetic)
        report(out, meta)
        return 0
    raw_path = Path(a.raw) if a.raw else out.with_name(out.name + ".cap")
    port = open_port(a.port)
    try:
        port.reset_input_buffer()  # bytes from before this capture are not part of it
    except Exception:  # noqa: BLE001 - URLs without an input buffer (socket://) have nothing to flush
        pass
    header = {"port": a.port, "duration_s": a.duration, "profile": a.profile, "axis": a.axis, "seed": a.seed,
              "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds"),
              "host": "twin.capture", "protocol_version": P.PROTOCOL_VERSION, "label_synthetic": a.label_synthetic}
    writer = RawWriter(raw_path, header)
    stats = LinkStats(a.duration)
    resync = Resync(stats)

    def connect(port):
        c = DeviceClient(port, on_raw=lambda d, t: writer.write(DIR_RX, d, t), on_frame=resync.frame,
                         on_error=stats.add_error, timeout_s=a.timeout, retries=a.retries)
        c.on_sent = lambda f, t: writer.write(DIR_TX, f, t)
        return c

    client = connect(port)
    wall_t0 = time.monotonic()
    progress = Progress(a.quiet)
    end, detail, started, code = "duration", "", False, 0
    retries_before = 0  # resends on the connections before this one
    try:
        try:
            client.info()
        except DeviceRefused as e:
            writer.note(warning=str(e))
        except LinkError as e:
            if a.start or not client.connected:
                raise
            writer.note(warning=f"no INFO: {e}")
        if a.start:
            seq = client.next_seq()
            writer.note(start_seq=seq)
            stats.arm_on(seq)
            client.start(a.loop, seq=seq)
            started = True
        while True:
            client.protocol.lost.wait(0.1)
            progress.show(stats)
            if not client.connected:
                end, detail, code = "disconnected", str(client.protocol.lost_reason or "port closed"), EXIT_CUT_SHORT
                if a.reconnect is None:
                    break
                # The same port path, polled until it is back; the frames after the gap continue the run.
                writer.note(reconnect={"event": "lost", "detail": detail})
                client.close()
                if not a.quiet:
                    print(f"\ncapture: the port went away ({detail}); waiting up to {a.reconnect:g} s for it",
                          file=sys.stderr, flush=True)
                waited_from = time.monotonic()
                back = wait_for_port(a.port, a.reconnect)
                wall_t0 += time.monotonic() - waited_from  # the wall-clock bound counts connected time only
                if back is None:
                    writer.note(reconnect={"event": "gave_up", "waited_s": a.reconnect})
                    detail += f"; the port did not come back within {a.reconnect:g} s"
                    break
                writer.note(reconnect={"event": "reopened"})
                retries_before += client.retries_used
                resync.expect()
                client = connect(back)
                end, detail, code = "duration", "", 0
                continue
            if resync.broken:
                end, detail, code = "device_restarted", resync.broken, EXIT_CUT_SHORT
                break
            if stats.complete:
                end = "duration"
                break
            if stats.finished and not a.loop:
                end = "finished"
                break
            link = client.protocol
            if time.monotonic() - link.last_frame_monotonic > a.idle_timeout:  # bytes that never make a frame are silence
                noise = (f"{link.bytes_since_frame} bytes and {link.errors_since_frame} undecodable frames came and no "
                         "valid frame" if link.bytes_since_frame else "nothing received")
                end, detail, code = "silent", f"{noise} for {a.idle_timeout:g} s", EXIT_CUT_SHORT
                break
            if a.duration is not None and time.monotonic() - wall_t0 > a.duration + a.idle_timeout:
                # --duration counts device ticks; a device whose ticks stall (or that sends none) ends by the wall clock too
                end, detail, code = "silent", (f"the device counted {stats.device_span_s:.3f} s of its "
                                               f"{a.duration:g} s in {a.duration + a.idle_timeout:g} s of wall time"), EXIT_CUT_SHORT
                break
    except KeyboardInterrupt:
        end = "interrupted"
    except LinkError as e:
        end, detail, code = "device_error", str(e), EXIT_DEVICE
    finally:
        if started and client.connected:
            try:
                client.stop()
            except LinkError:
                pass
        retries = retries_before + client.retries_used
        client.close()
        writer.note(end=end, detail=detail, retries=retries)
        writer.close()
    progress.show(stats, final=True)
    if code == EXIT_DEVICE and stats.telemetry_frames == 0:
        print(f"capture: {detail}; the raw capture is in {raw_path}", file=sys.stderr)
        return code
    meta, stats = convert(raw_path, out, a.duration, prof, a.imu_params, a.mount_params, a.axis, a.drift_limit_ppm)
    raw_path.unlink()  # it now lives in the run folder as raw.cap
    report(out, meta)
    if end == "disconnected":
        print(f"capture: the device disconnected ({detail}) after {meta['capture']['device_duration_s']:.3f} s of "
              f"device time; {out} holds the {meta['capture']['telemetry_frames']} frames received, up to the last "
              f"good one (seq {meta['capture']['last_good_seq']})", file=sys.stderr)
    elif end == "silent":
        print(f"capture: the device went silent ({detail}); {out} holds what was received", file=sys.stderr)
    elif end == "device_restarted":
        print(f"capture: {detail}; {out} holds what was received", file=sys.stderr)
    elif code == EXIT_DEVICE:
        print(f"capture: {detail}", file=sys.stderr)
    for g in meta["capture"].get("reconnects") or []:
        if g["port_back_utc"] is None:
            continue  # the one that did not come back: said above
        lost = "?" if g["frames_lost"] is None else g["frames_lost"]
        print(f"capture: reconnected after {g['port_down_s']} s without the port; {lost} frames lost "
              f"({g['device_gap_s']} s of device time)", file=sys.stderr)
    return code


def report(out: Path, meta: dict) -> None:
    c = meta["capture"]
    if meta.get("synthetic"):
        print(f"SYNTHETIC run: {meta['synthetic']['note']}")
    print(f"wrote {out}  ({c['telemetry_frames']} telemetry frames over {c['device_duration_s']:.3f} s of device time, "
          f"end: {c['end']})")
    counts = meta["fault_counts"]
    if counts:
        print("faults seen: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    else:
        print("faults seen: none")
    drift = c["clock"]["drift_ppm"]
    if drift is not None:
        print(f"device clock against the host: {drift:+.0f} ppm")
    if c.get("damaged_spans"):
        spans = [f for f in meta["faults"] if f["kind"] == "damaged_span"]
        shown = ", ".join(f"{f['start_byte']}-{f['end_byte']}" for f in spans[:3]) + (", ..." if len(spans) > 3 else "")
        what = (f"{c['damaged_spans']} damaged span(s) of the raw file, {c['damaged_bytes']} bytes "
                f"({c['damaged_records_lost']} records) skipped")
        print(f"raw file damage: {what}, at bytes {shown}; every record that checks was kept")
        print(f"capture: warning: {what}; the rest was read (meta.json lists the spans)", file=sys.stderr)
