"""python -m bench {render,circle,calibration,edges,holes} [--quick]"""

import argparse

from bench import calibration, circle, edges, holes, render


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench")
    parser.add_argument("which", choices=["render", "circle", "calibration", "edges", "holes"])
    parser.add_argument("--quick", action="store_true", help="fewer runs, for a smoke test")
    args = parser.parse_args()
    benches = {
        "render": render.main,
        "circle": circle.main,
        "calibration": calibration.main,
        "edges": edges.main,
        "holes": holes.main,
    }
    benches[args.which](args.quick)


main()
