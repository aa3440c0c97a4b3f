"""What the service loads: the demo (and the renderer behind it) only with --demo."""

import subprocess
import sys


def test_the_app_loads_no_demo_and_no_renderer() -> None:
    probe = (
        "import sys\n"
        "from app.main import create_app\n"
        "create_app()\n"
        "print(sorted(m for m in sys.modules\n"
        "             if m == 'app.demo' or m.startswith('measurement.synthetic')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "[]", out.stdout
