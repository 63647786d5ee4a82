"""The installed ``kbref`` command: the core commands of ``reference.cli`` and the interchange
with the peers' camera files, which needs the peers' libraries (OpenCV's FileStorage, mrcal).

  kbref export RESULT.json --to opencv|mrcal|kalibr|colmap OUT [--image-size W H]
  kbref import CAMERA.yml --from opencv|kalibr MODEL.json

Same error rules and exit statuses as every kbref command (reference/cli.py, docs/exit-status.md).
NOT IN PAPER.
"""
from __future__ import annotations

import argparse
import sys

from reference import cli


def image_size_part(text: str) -> int:
    """One of W, H: a whole number of pixels, 1 … ``interchange.MAX_IMAGE_SIDE``."""
    from .interchange import MAX_IMAGE_SIDE
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of pixels") from None
    if not 1 <= n <= MAX_IMAGE_SIDE:
        raise argparse.ArgumentTypeError(f"{n} is not an image side in pixels (1 … {MAX_IMAGE_SIDE})")
    return n


def cmd_export(a) -> int:
    from .interchange import export
    print(export(a.calibration, a.to, a.out, a.image_size), file=sys.stderr)
    return cli.EXIT_OK


def cmd_import(a) -> int:
    from .interchange import import_model
    print(import_model(a.file, a.fmt, a.out), file=sys.stderr)
    return cli.EXIT_OK


def add_interchange(sub) -> None:
    from .interchange import FORMATS
    e = sub.add_parser("export", help="write a kbref calibration or model in a peer's camera format")
    e.add_argument("calibration", help="RESULT.json of kbref calibrate, or a MODEL.json")
    e.add_argument("--to", required=True, choices=FORMATS)
    e.add_argument("--image-size", nargs=2, type=image_size_part, metavar=("W", "H"))
    e.add_argument("out", type=cli.output_path, help="the camera file to write (atomically)")
    e.set_defaults(func=cmd_export)
    i = sub.add_parser("import", help="read a peer's fisheye camera file into a kbref p9 MODEL.json")
    i.add_argument("file")
    i.add_argument("--from", dest="fmt", required=True, choices=("opencv", "kalibr"))
    i.add_argument("out", type=cli.output_path, help="MODEL.json to write (atomically)")
    i.set_defaults(func=cmd_import)


def main(argv=None) -> int:
    return cli.run(cli.build_parser((add_interchange,)), argv)


if __name__ == "__main__":
    sys.exit(main())
