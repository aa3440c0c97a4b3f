"""python -m bench {render,circle,calibration,edges} [--quick]"""

import argparse

from bench import calibration, circle, edges, render


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench")
    parser.add_argument("which", choices=["render", "circle", "calibration", "edges"])
    parser.add_argument("--quick", action="store_true", help="fewer runs, for a smoke test")
    args = parser.parse_args()
    benches = {
        "render": render.main,
        "circle": circle.main,
        "calibration": calibration.main,
        "edges": edges.main,
    }
    benches[args.which](args.quick)


main()
