"""`graspling fidelity`: the simulated lab measured, before anyone looks at two-stage against control.

    graspling fidelity --sims 2 --json           # the default grids; {"figures": {...}} on stdout
    graspling fidelity --quick --out runs/fq     # coarse grids, about a minute
    graspling fidelity --cell-cm 4 --objects soup_can,juice_box --extra-positions 1
    graspling fidelity --positions="-0.40,0.12;-0.33,0.20"   # the extra positions given

Writes fidelity.md, fidelity.json and PNG figures into --out: the workspace map (kinematic beside
physical, both styles), the success regions per object, position and axis, the perception error, the
needed correction over the table and the palm error the body's joint offsets cause. Bus-free: --sims
worker processes, each with its own simulated robot of the same body (--seed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import IO, Any

from graspling.fidelity.config import FidelityConfig, quick
from graspling.shared.errors import error_document


def _positions(text: str) -> tuple[tuple[float, float], ...]:
    try:
        pairs = [tuple(float(v) for v in part.split(",")) for part in text.split(";") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--positions wants 'x,y;x,y' in m, not {text!r}") from None
    if not pairs or any(len(pair) != 2 for pair in pairs):
        raise argparse.ArgumentTypeError(f"--positions wants 'x,y;x,y' in m, not {text!r}")
    return tuple((pair[0], pair[1]) for pair in pairs)


def build_parser() -> argparse.ArgumentParser:
    defaults = FidelityConfig()
    parser = argparse.ArgumentParser(
        prog="graspling fidelity",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, help="output folder (default runs/fidelity-<date>-<time>)")
    parser.add_argument("--json", action="store_true", help='print {"figures": {...}} alone on stdout')
    parser.add_argument("--quick", action="store_true", help="coarse grids (8 cm cells, soup can, 3 cm scan steps)")
    parser.add_argument("--sims", type=int, default=defaults.sims, help="simulated robots (processes) in parallel")
    parser.add_argument("--seed", type=int, default=defaults.seed, help="the body: draws its joint offsets")
    parser.add_argument("--cell-cm", type=float, help=f"workspace grid cell (default {100 * defaults.cell_m:g})")
    parser.add_argument("--object", help=f"the workspace map's object (default {defaults.object})")
    parser.add_argument("--objects", help="success regions' objects, comma-separated (default: the training set)")
    parser.add_argument(
        "--extra-positions",
        type=int,
        help=f"positions beside the stage-1 ones, from the held cells (default {defaults.extra_positions})",
    )
    parser.add_argument(
        "--positions",
        type=_positions,
        help="extra positions (m) instead of chosen ones: --positions=x,y;x,y (with '=': they start with a minus)",
    )
    parser.add_argument("--scan-span-cm", type=float, help=f"scan ± this (default {100 * defaults.scan_span_m:g})")
    parser.add_argument("--scan-step-cm", type=float, help=f"scan step (default {100 * defaults.scan_step_m:g})")
    parser.add_argument(
        "--workspace-body",
        choices=("calibrated", "seed"),
        help="the workspace map's body: calibrated (no joint offsets or loop shortfall, the default) or the seed's",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def config_from(args: argparse.Namespace) -> FidelityConfig:
    """The measurement's config from the flags: --quick's grids first, then any flag given."""
    config = FidelityConfig(sims=args.sims, seed=args.seed)
    if args.quick:
        config = quick(config)
    changes: dict[str, Any] = {}
    if args.cell_cm is not None:
        changes["cell_m"] = args.cell_cm / 100
    if args.object:
        changes["object"] = args.object
    if args.objects:
        changes["objects"] = tuple(name.strip() for name in args.objects.split(",") if name.strip())
    if args.extra_positions is not None:
        changes["extra_positions"] = args.extra_positions
    if args.positions is not None:
        changes["positions"] = args.positions
    if args.scan_span_cm is not None:
        changes["scan_span_m"] = args.scan_span_cm / 100
    if args.scan_step_cm is not None:
        changes["scan_step_m"] = args.scan_step_cm / 100
    if args.workspace_body is not None:
        changes["workspace_body"] = args.workspace_body
    config = replace(config, **changes)
    if config.sims < 1 or config.cell_m <= 0 or config.scan_step_m <= 0 or config.scan_span_m < 0:
        raise ValueError("--sims must be ≥ 1, --cell-cm and --scan-step-cm > 0, --scan-span-cm ≥ 0")
    return config


@contextlib.contextmanager
def stdout_kept_for_json() -> Iterator[IO[str]]:
    """A text stream on the original stdout, with fd 1 pointing at stderr meanwhile.

    PyBullet's C code prints to fd 1 (``argv[0]=`` and build banners when a world opens, in every
    worker process too), which would corrupt ``--json`` output that must be JSON alone; Python-level
    redirection does not reach C, so the descriptor itself is moved, before any worker is forked.
    """
    sys.stdout.flush()
    original = os.dup(1)
    os.dup2(2, 1)
    stream = os.fdopen(original, "w")
    try:
        yield stream
    finally:
        sys.stdout.flush()
        stream.flush()
        os.dup2(original, 1)
        stream.close()


def progress_bars(enabled: bool) -> Callable[[str, int], Callable[[int], object]]:
    """One tqdm bar per phase on stderr; a phase's bar closes when the next starts (or with total 0)."""
    bars: list[Any] = []

    def start(phase: str, total: int) -> Callable[[int], object]:
        for bar in bars:
            bar.close()
        bars.clear()
        if not enabled or total == 0:
            return lambda _n: None
        from tqdm import tqdm

        bar = tqdm(total=total, desc=phase, file=sys.stderr, unit="job", dynamic_ncols=True, leave=True)
        bars.append(bar)
        return bar.update  # type: ignore[no-any-return]

    return start


def _commit() -> str | None:
    try:
        done = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None if done.returncode == 0 else None


def run(args: argparse.Namespace, argv: list[str]) -> dict[str, Any]:
    """Measure, write the outputs; the figures."""
    from graspling.fidelity.measure import figures, measure
    from graspling.fidelity.report import write_outputs

    config = config_from(args)
    out = args.out or Path("runs") / time.strftime("fidelity-%Y%m%d-%H%M%S")
    progress = progress_bars(not args.no_progress)
    measurement = measure(config, progress)
    progress("", 0)  # close the last bar
    result = figures(measurement)
    command = " ".join(["graspling fidelity", *argv])
    write_outputs(out, measurement, result, command, _commit())
    print(f"graspling fidelity: wrote {out}/fidelity.md", file=sys.stderr)
    return result


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    if not args.json:
        try:
            result = run(args, argv)
        except ValueError as error:
            print(f"graspling fidelity: {error}", file=sys.stderr)
            return 2
        for key in ("workspace_cm2", "workspace_x_cm", "workspace_y_cm", "success_fraction", "palm_error_cm"):
            print(f"{key}: {json.dumps(result[key])}")
        return 0
    with stdout_kept_for_json() as stdout:
        try:
            result = run(args, argv)
        except ValueError as error:  # a flag or a name the measurement cannot use
            print(f"graspling fidelity: {error}", file=sys.stderr)
            stdout.write(json.dumps(error_document("bad_request", str(error))) + "\n")
            return 2
        except Exception as error:  # anything else still answers in JSON, and in one line on stderr
            if os.environ.get("GRASPLING_TRACEBACK"):
                traceback.print_exc()
            message = f"{type(error).__name__}: {error}"
            print(f"graspling fidelity: {message} (GRASPLING_TRACEBACK=1 shows where)", file=sys.stderr)
            stdout.write(json.dumps(error_document("failed", message)) + "\n")
            return 1
        stdout.write(json.dumps({"figures": result}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
