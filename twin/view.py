"""`python -m twin.view`: one run folder, or two side by side, in the rerun viewer.

    python -m twin.view RUN                       # the native viewer (the default)
    python -m twin.view HW_RUN TWIN_RUN --rrd pair.rrd
    python -m twin.view RUN_A RUN_B --serve       # web viewer on http://127.0.0.1:9090
    python -m twin.view RUN_A RUN_B --labels hw twin --offset-s 0 0.007

Two runs must be of the same axis; both are put on one clock with the start
of each profile at 0 s (``--offset-s`` shifts them, for an alignment found
elsewhere). A hardware run's missing signals leave their views empty.

This module also gives every recording command its viewer options
(:func:`add_viewer_args`, :func:`start_recorder`): ``twin.run`` uses them.
It imports neither rerun nor twin.viewing.viz until a recording is asked for, so a
command run without those options never loads rerun.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from twin.cli import EXIT_BAD_INPUT, Parser
from twin.output import check_file
from twin.errors import InputError

DEFAULT_WEB_PORT = 9090  # rerun's own defaults
DEFAULT_GRPC_PORT = 9876


def add_viewer_args(parser: argparse.ArgumentParser,
                    description: str | None = "rerun is loaded only when one of --rrd, --spawn, --serve is given") -> None:
    """Add --rrd FILE, --spawn, --serve (and their ports) to a command's parser.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    description : str, optional
        Shown under the group's title in --help.
    """
    group = parser.add_argument_group("rerun viewer", description)
    group.add_argument("--rrd", metavar="FILE", default=None, help="save the rerun recording to FILE (.rrd), no viewer")
    group.add_argument("--spawn", action="store_true", help="open the native rerun viewer on the recording")
    group.add_argument("--serve", action="store_true", help="serve the rerun web viewer on 127.0.0.1 until Ctrl-C")
    group.add_argument("--web-port", type=int, default=DEFAULT_WEB_PORT, help=f"--serve: web viewer port (default {DEFAULT_WEB_PORT})")
    group.add_argument("--grpc-port", type=int, default=DEFAULT_GRPC_PORT, help=f"--serve: data port (default {DEFAULT_GRPC_PORT})")


def wants_viewer(args: argparse.Namespace) -> bool:
    """Whether any of --rrd, --spawn, --serve was given."""
    return bool(args.rrd or args.spawn or args.serve)


def check_viewer_args(args: argparse.Namespace) -> None:
    """Refuse viewer options that cannot work, before any long work is done.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`add_viewer_args`.

    Raises
    ------
    InputError
        A port out of range, an --rrd that names a folder, or --spawn without a display.
    """
    for name in ("web_port", "grpc_port"):
        port = getattr(args, name)
        if not 1 <= port <= 65535:
            raise InputError(f"--{name.replace('_', '-')} must be a port number 1-65535, got {port}")
    if args.serve and args.web_port == args.grpc_port:
        raise InputError("--web-port and --grpc-port must differ")
    if args.rrd and Path(args.rrd).is_dir():
        raise InputError(f"--rrd {args.rrd}: is a folder, expected a file name")
    if args.rrd:
        check_file(args.rrd)  # a file of the user's there is refused now, not after the run (twin/output.py)
    # Without a display the native viewer exits at once and the SDK would wait
    # for it to connect: say so now, before any work.
    if args.spawn and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError("--spawn needs a display (DISPLAY or WAYLAND_DISPLAY is not set): use --serve or --rrd FILE")


def record(run_dirs: Sequence[str | Path], args: argparse.Namespace, labels: Sequence[str] | None = None,
           offsets_s: Sequence[float] | None = None) -> dict[str, int] | None:
    """Make the recording of one or two run folders for each viewer option given.

    Parameters
    ----------
    run_dirs : sequence of str or Path
        One or two run folders.
    args : argparse.Namespace
        Parsed options of :func:`add_viewer_args`.
    labels : sequence of str, optional
        Entity roots; default from the runs' sources.
    offsets_s : sequence of float, optional
        Added to each run's profile clock.

    Returns
    -------
    dict of str to int or None
        Samples per entity path of the --rrd file; None without --rrd.

    Raises
    ------
    InputError
        A folder that is not a run, runs of different axes, bad labels.
    """
    from twin.runfolder import rundata

    runs = [rundata.read_run(d) for d in run_dirs]
    rundata.check_same_axis(runs)
    from twin.viewing import viz  # only here: rerun loads with it

    labels = viz.check_labels(labels, len(runs)) if labels else viz.default_labels(runs)
    counts = None
    if args.rrd:
        counts = viz.write_rrd(args.rrd, runs, labels, offsets_s)
        print(f"wrote {args.rrd}")
    if args.spawn:
        viz.spawn(runs, labels, offsets_s)
    if args.serve:
        viz.serve(runs, labels, offsets_s, web_port=args.web_port, grpc_port=args.grpc_port)
    return counts


class Recorder:
    """The --rrd recording of a command, prepared in a helper process while the command works.

    ``import rerun`` costs about 0.3 s in a fresh process, as much as the rest
    of the recording together. A helper process started before the run loads
    rerun on another core while the twin simulates, then waits for the run
    folder's path on its stdin. Spawning a viewer (--spawn, --serve) is
    interactive and stays in this process.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`add_viewer_args`.
    """

    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.helper: subprocess.Popen | None = None
        if args.rrd and not (args.spawn or args.serve):
            import twin

            env = dict(os.environ)
            # The helper finds this very twin package, whatever put it on sys.path.
            env["PYTHONPATH"] = os.pathsep.join([str(Path(twin.__file__).resolve().parent.parent), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
            # When this process ends (an error, Ctrl-C) the pipe closes and the
            # helper, reading end-of-file, exits without writing anything.
            self.helper = subprocess.Popen([sys.executable, "-c", "import twin.view as v; raise SystemExit(v._helper_main())"],
                                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)

    def record(self, run_dirs: Sequence[str | Path], labels: Sequence[str] | None = None,
               offsets_s: Sequence[float] | None = None) -> None:
        """Record the finished run folders (see :func:`record`).

        Raises
        ------
        InputError
            As :func:`record`, relayed from the helper.
        """
        if self.helper is None:
            record(run_dirs, self.args, labels, offsets_s)
            return
        job = {"runs": [str(d) for d in run_dirs], "rrd": self.args.rrd, "labels": labels, "offsets_s": offsets_s}
        out, err = self.helper.communicate(json.dumps(job) + "\n")
        sys.stdout.write(out)
        if self.helper.returncode == EXIT_BAD_INPUT:
            raise InputError(err.strip().splitlines()[-1] if err.strip() else "the recording failed")
        if self.helper.returncode != 0:
            raise RuntimeError(f"the rerun recording helper failed (exit {self.helper.returncode}):\n{err}")


def start_recorder(args: argparse.Namespace) -> Recorder | None:
    """A :class:`Recorder` when a viewer option was given, else None (and rerun is never loaded).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`add_viewer_args`.

    Returns
    -------
    Recorder or None
    """
    return Recorder(args) if wants_viewer(args) else None


def _helper_main() -> int:
    """The helper process of :class:`Recorder`: load rerun, then record the job read from stdin."""
    from twin.viewing import viz  # noqa: F401  (the point: rerun loads now, while the parent simulates)

    line = sys.stdin.readline()
    if not line.strip():
        return 0  # the parent gave up: write nothing
    job = json.loads(line)
    args = argparse.Namespace(rrd=job["rrd"], spawn=False, serve=False)
    try:
        record(job["runs"], args, job["labels"], job["offsets_s"])
        code = 0
    except InputError as e:
        print(e, file=sys.stderr)
        code = EXIT_BAD_INPUT
    sys.stdout.flush()
    sys.stderr.flush()
    # The file is complete and renamed; skip rerun's interpreter teardown (about 0.1 s).
    os._exit(code)


def parse_args(argv):
    parser = Parser(description=__doc__.splitlines()[0],
                                     epilog="With none of --rrd, --spawn, --serve the native viewer is opened (--spawn).")
    parser.add_argument("runs", nargs="+", metavar="RUN", help="one or two run folders (twin or hardware)")
    parser.add_argument("--labels", nargs="+", default=None, help="entity names of the runs (default: their sources, e.g. hardware twin)")
    parser.add_argument("--offset-s", nargs="+", type=float, default=None, help="seconds added to each run's clock (default 0: profiles start together)")
    add_viewer_args(parser, description=None)
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if len(args.runs) > 2:
        raise InputError(f"give one or two run folders, got {len(args.runs)}")
    if args.offset_s is not None and len(args.offset_s) != len(args.runs):
        raise InputError(f"--offset-s needs {len(args.runs)} value(s), got {len(args.offset_s)}")
    if not wants_viewer(args):
        args.spawn = True  # a viewing command with nothing asked: show it
    check_viewer_args(args)
    record(args.runs, args, labels=args.labels, offsets_s=args.offset_s)
    return 0


if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
