"""``jbr mixing``: the mixing analysis from the command line.

The main ``jbr`` parser (``jbr.cli``) calls :func:`add_subcommand` on its subparsers;
the chosen subcommand's ``func`` (here :func:`run`) gets the parsed arguments and
returns the exit status.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_subcommand", "run"]

_EPILOG = """\
examples:
  jbr mixing video.mp4 --vessel 200,40,120,380 --fps 1000
  jbr mixing video.mp4 --vessel auto --window 0.5,2.5 --out mix.csv --out mix.png
  jbr mixing video.avi --vessel 200,40,120,380 --track wrap --cell 4 --windowed 0.2

outputs (--out, repeatable; the kind follows the extension):
  .csv   per-frame series (time_s, offset_px, mean, variance, cv, cv_lateral, ...)
  .nc    series, profiles and the time-averaged frame (netCDF, via xarray)
  .json  summary: settings and the time-averaged frame's variances and CVs
  .png/.pdf/.svg  the time-averaged frame (thesis Fig. 5-10/5-11); the CV time
         series goes to <name>_series.<ext>
With --windowed, a .csv output also gets <name>_windows.csv.
Exit status: 0 on success, 2 on bad input (the message says which argument).
"""


def add_subcommand(subparsers: Any) -> None:
    """Add the ``mixing`` subcommand to an argparse ``subparsers`` object.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned.
    """
    p = subparsers.add_parser(
        "mixing",
        help="concentration variance / CV of a JBR video (thesis 1.2, 5.2)",
        description=(
            "Mixing analysis of a high-speed video of white sand in a transparent vessel "
            "against black: pixels are classed sand/background, and the concentration "
            "variance and CV (std/mean) over all cells, column averages (lateral) and "
            "row averages (vertical) are computed per frame and for the time-averaged "
            "frame (thesis 1.2, 5.2.2)."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("video", help="video file (OpenCV; needs pip install jbr[video])")
    p.add_argument("--vessel", default=None, metavar="x,y,w,h|auto",
                   help="vessel box in pixels of the first frame (x, y of the top-left "
                        "corner), or 'auto' to find it inside the white wrap; default: "
                        "the whole frame")
    p.add_argument("--track", default="auto", metavar="auto|wrap|none|x,y,w,h",
                   help="follow the vessel as it moves: 'wrap' (the white wrap beside "
                        "it), a marker box x,y,w,h that moves with it, or 'none'; "
                        "'auto' (default) is 'wrap' with --vessel auto, else 'none'")
    p.add_argument("--fps", type=float, default=None,
                   help="recording frame rate, Hz (default: the rate stored in the file)")
    p.add_argument("--ignore-file-fps", action="store_true",
                   help="accept an --fps that differs from the file's stored rate "
                        "(high-speed cameras often store a playback rate)")
    p.add_argument("--threshold", default="otsu", metavar="otsu|T",
                   help="sand is gray > T (0-254); 'otsu' (default): Otsu's threshold of "
                        "the vessel region over all frames")
    p.add_argument("--cell", type=int, default=1, metavar="N",
                   help="cell side in pixels (default 1: one pixel per cell)")
    p.add_argument("--window", default=None, metavar="t0,t1",
                   help="time span [t0, t1) in s of the frames averaged into the "
                        "time-averaged frame (default: all)")
    p.add_argument("--windowed", type=float, default=None, metavar="SECONDS",
                   help="also report the lateral/vertical CV of back-to-back "
                        "time-averaged windows of this length (min and max)")
    p.add_argument("--margin", type=int, default=0, metavar="PX",
                   help="with --vessel auto: pixels left out inside the wrap")
    p.add_argument("--max-shift", type=int, default=None, metavar="PX",
                   help="largest vessel displacement searched when tracking")
    p.add_argument("--max-frames", type=int, default=None, metavar="N",
                   help="analyse only the first N frames")
    p.add_argument("--out", action="append", default=[], metavar="FILE",
                   help="write results; .csv, .nc, .json or .png/.pdf/.svg (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _pair(text: str, name: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{name}={text!r}; allowed: two numbers t0,t1 (s)") from None
    return a, b


def _threshold(text: str) -> Any:
    if text.strip().lower() == "otsu":
        return "otsu"
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"--threshold={text!r}; allowed: 'otsu' or a gray level 0-254"
                         ) from None


def _marker(text: str) -> Any:
    t = text.strip().lower()
    if t == "none":
        return None
    if t in ("auto", "wrap"):
        return t
    return text


def run(args: argparse.Namespace) -> int:
    """Run ``jbr mixing`` with parsed arguments; returns the exit status."""
    from .analysis import analyse

    try:
        for f in args.out:
            if Path(f).suffix.lower() not in (".csv", ".nc", ".json", ".png", ".pdf",
                                              ".svg"):
                raise ValueError(f"--out={f!r}; allowed: a .csv, .nc, .json, .png, .pdf "
                                 "or .svg file")
        vessel = args.vessel
        if vessel is not None and vessel.strip().lower() == "auto":
            vessel = "auto"
        res = analyse(
            args.video, vessel=vessel, fps=args.fps, marker=_marker(args.track),
            threshold=_threshold(args.threshold), cell=args.cell,
            window=_pair(args.window, "--window") if args.window else None,
            margin=args.margin, max_shift=args.max_shift, max_frames=args.max_frames,
            check_fps=not args.ignore_file_fps,
            progress=False if args.no_progress else None,
        )
        windows = res.windowed(args.windowed) if args.windowed is not None else None
    except (ValueError, FileNotFoundError, ImportError) as exc:
        print(f"jbr mixing: error: {exc}", file=sys.stderr)
        return 2

    a = res.average
    t0, t1 = res.window_time
    print(f"{res.source}: {res.n_frames} frames at {res.fps:g} fps; vessel "
          f"{res.vessel} (x,y,w,h px), tracked: {'yes' if res.marker else 'no'}, "
          f"offset range {int(res.offset.min())}..{int(res.offset.max())} px")
    print(f"threshold {res.threshold:g} (sand is gray > threshold), cell {res.cell} px")
    print(f"time-averaged frame [{t0:.6g}, {t1:.6g}) s: mean concentration {a.mean:.6g}")
    print(f"  variance {a.variance:.6g}   CV {a.cv:.6g}")
    print(f"  lateral variance {a.variance_lateral:.6g}   CV lateral {a.cv_lateral:.6g}")
    print(f"  vertical variance {a.variance_vertical:.6g}   CV vertical "
          f"{a.cv_vertical:.6g}")
    if windows is not None:
        print(f"windows of {args.windowed:g} s ({len(windows)}): CV lateral "
              f"{windows.cv_lateral.min():.6g}..{windows.cv_lateral.max():.6g}, "
              f"CV vertical {windows.cv_vertical.min():.6g}.."
              f"{windows.cv_vertical.max():.6g}")
    for f in args.out:
        path = Path(f)
        ext = path.suffix.lower()
        if ext == ".csv":
            res.to_pandas().to_csv(path)
            if windows is not None:
                windows.to_csv(path.with_name(path.stem + "_windows.csv"), index=False)
        elif ext == ".nc":
            res.to_xarray().to_netcdf(path)
        elif ext == ".json":
            summary = {"n_frames": res.n_frames, **res._attrs()}
            path.write_text(json.dumps(summary, indent=2) + "\n")
        else:
            import matplotlib.pyplot as plt

            for kind, p in (("frame", path),
                            ("series", path.with_name(path.stem + "_series" + ext))):
                fig = res.plot(kind)
                fig.savefig(p, dpi=120)
                plt.close(fig)
        print(f"wrote {path}")
    return 0
