"""omniteleop calibrate IMAGES... --model mei|ds|eucm|kb|ocam --board COLSxROWS --square M
--out FILE: a camera's model from photographs of a checkerboard.

COLSxROWS counts the board's inner corners. FILE's suffix picks its format: .yaml/.yml/.xml
OpenCV's (cv2.omnidir for mei, cv2.fisheye for kb; Kalibr's camchain for ds and eucm),
.txt OCamCalib's calib_results.txt (ocam), .json the sequence format's camera.json.
Beside it: FILE's stem + "-camchain.yaml" (Kalibr, where Kalibr has the model) and
"-overlays/" (each photograph with its corners found, green, and as the model puts them,
red), and a table of every view.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import cv2
import numpy as np

from tracking.errors import CalibrationError, ConfigError, OmniteleopError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="omniteleop calibrate", description=__doc__.split("\n")[0])
    p.add_argument("images", nargs="+", help="photographs of the board (any image format)")
    p.add_argument("--model", required=True, choices=("mei", "ds", "eucm", "kb", "ocam"))
    p.add_argument("--board", required=True, help="inner corners, COLSxROWS (e.g. 11x7)")
    p.add_argument("--square", required=True, type=float, help="the squares' side, metres")
    p.add_argument("--out", required=True, help="the calibration file to write")
    p.add_argument(
        "--refine", type=int, default=1, help="rounds of corner refinement in rectified views"
    )
    p.add_argument("--check", action="store_true", help="held-out line straightness (slower)")
    return p


def parse_board(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"(\d+)[xX](\d+)", text.strip())
    if m is None or min(int(m.group(1)), int(m.group(2))) < 2:
        raise ConfigError(f"--board {text!r}: expected COLSxROWS inner corners, e.g. 11x7")
    return int(m.group(1)), int(m.group(2))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except OmniteleopError as exc:
        print(f"omniteleop calibrate: error: {exc}", file=sys.stderr)
        return 2


def run(args) -> int:
    from tracking.cameras.calibrate import (
        BoardView,
        calibrate,
        held_out_straightness_px,
        straightness_px,
    )
    from tracking.cameras.corners import find_board

    cols, rows = parse_board(args.board)
    if not args.square > 0:
        raise ConfigError("--square must be > 0 metres")
    out = Path(args.out)
    if out.suffix not in (".yaml", ".yml", ".xml", ".txt", ".json"):
        raise ConfigError(f"--out {out}: the suffix must be .yaml, .yml, .xml, .txt or .json")
    if out.suffix == ".txt" and args.model != "ocam":
        raise ConfigError("a .txt calibration is OCamCalib's: --model ocam")
    images, views, size = {}, [], None
    for path in args.images:
        grey = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise ConfigError(f"{path}: not an image")
        if size is None:
            size = (grey.shape[1], grey.shape[0])
        elif (grey.shape[1], grey.shape[0]) != size:
            raise ConfigError(f"{path} is {grey.shape[1]}x{grey.shape[0]}, the first {size}")
        name = Path(path).name
        images[name] = grey
        board = find_board(grey)
        if board is None:
            print(f"{name}: no board found", file=sys.stderr)
            continue
        span = sorted(board.size)
        if span[0] > min(cols, rows) or span[1] > max(cols, rows):
            print(f"{name}: a grid of {board.size} is not the {cols}x{rows} board", file=sys.stderr)
            continue
        views.append(BoardView(name, board.uv, board.ij))
        print(f"{name}: {len(board.uv)} of {cols * rows} corners", file=sys.stderr)
    if len(views) < 3:
        raise CalibrationError(f"a board was found in {len(views)} photographs: 3 are needed")
    result = calibrate(
        views,
        args.model,
        size,
        args.square,
        log=lambda s: print(s, file=sys.stderr),
        images=images,
        refine_rounds=args.refine,
    )
    straight = {v.name: straightness_px(result.model, v) for v in views}
    held = held_out_straightness_px(views, result, args.square) if args.check else {}
    write_outputs(out, result.model, result, args.model)
    write_overlays(out, images, views, result, args.square)
    print(report(views, result, straight, held, len(args.images)))
    return 0


def write_outputs(out: Path, model, result, kind: str) -> None:
    from tracking.cameras.files import write_kalibr, write_ocamcalib, write_opencv
    from tracking.cameras.mounted import DEFAULT_FRAME, MountedCamera

    out.parent.mkdir(parents=True, exist_ok=True)
    extra = {"rms": result.rms_px, "views_used": len(result.view_rms_px)}
    if out.suffix == ".json":
        mounted = MountedCamera(model, frame=DEFAULT_FRAME.get(model.MODEL, "forward"))
        out.write_text(json.dumps(mounted.to_dict(), indent=1))
    elif out.suffix == ".txt":
        write_ocamcalib(out, model)
    elif kind in ("mei", "kb"):
        write_opencv(out, model, extra)
    elif kind in ("ds", "eucm"):
        write_kalibr(out, model)
    else:
        raise ConfigError("OpenCV and Kalibr have no file for OCamCalib's model: --out FILE.txt")
    if kind != "ocam":
        write_kalibr(out.with_name(out.stem + "-camchain.yaml"), model)


def write_overlays(out: Path, images, views, result, square_m: float) -> None:
    from tracking.cameras.calibrate import reprojected

    folder = out.with_name(out.stem + "-overlays")
    folder.mkdir(parents=True, exist_ok=True)
    for v in views:
        img = cv2.cvtColor(images[v.name], cv2.COLOR_GRAY2BGR)
        for x, y in v.uv:
            cv2.circle(img, (int(round(x)), int(round(y))), 3, (0, 200, 0), 1)
        if v.name in result.poses:
            for x, y in reprojected(result, v, square_m):
                if np.isfinite(x) and np.isfinite(y):
                    cv2.drawMarker(
                        img, (int(round(x)), int(round(y))), (0, 0, 255), cv2.MARKER_CROSS, 5, 1
                    )
            text = f"{v.name}: RMS {result.view_rms_px[v.name]:.2f} px"
        else:
            text = f"{v.name}: dropped ({result.dropped.get(v.name, '')})"
        cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 255, 255), 1)
        cv2.imwrite(str(folder / (Path(v.name).stem + ".png")), img)


def report(views, result, straight, held, n_images: int) -> str:
    lines = [
        f"model {type(result.model).__name__}: RMS {result.rms_px:.3f} px over"
        f" {len(result.view_rms_px)} views ({len(views)} with a board, {n_images} photographs)",
        "",
        "| view | corners | RMS px | lines straight px | held out px | kept |",
        "|---|---|---|---|---|---|",
    ]
    for v in views:
        rms = result.view_rms_px.get(v.name)
        lines.append(
            f"| {v.name} | {len(v.uv)} | {'' if rms is None else f'{rms:.3f}'} |"
            f" {straight[v.name]:.3f} | {held.get(v.name, float('nan')):.3f} |"
            f" {'yes' if rms is not None else 'no: ' + result.dropped.get(v.name, '')} |"
        )
    return "\n".join(lines)
