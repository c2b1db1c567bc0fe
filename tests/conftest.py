"""Session-wide test settings."""

from __future__ import annotations

import os
import tempfile

# MAVLink signing persists each key's last outgoing timestamp (gcs_bezier/link/signing.py):
# the tests' keys must not leave files in the user's state directory
os.environ["GCS_BEZIER_STATE_DIR"] = tempfile.mkdtemp(prefix="gcs-bezier-test-state-")

# One BLAS thread per test process: the suite runs in two workers on a 2-core machine, and a
# planner test's OpenBLAS threads on both cores would stall the other worker's flight (whose
# mock vehicles fly in real time)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
