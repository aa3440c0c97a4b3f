"""python -m bench {render,circle,calibration} [--quick]"""

import argparse

from bench import calibration, circle, render


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench")
    parser.add_argument("which", choices=["render", "circle", "calibration"])
    parser.add_argument("--quick", action="store_true", help="fewer runs, for a smoke test")
    args = parser.parse_args()
    {"render": render.main, "circle": circle.main, "calibration": calibration.main}[args.which](
        args.quick
    )


main()
