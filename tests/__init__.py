"""The test suite. Loaded before any test module, so the thread settings below come before
numpy: with pytest-xdist running a test process per core, each process keeps to one thread
(the OpenBLAS and OpenCV threads of several processes would only contend for the cores)."""

import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")
