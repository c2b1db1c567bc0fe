"""Session-wide test settings."""

from __future__ import annotations

import os
import tempfile

# MAVLink signing persists each key's last outgoing timestamp (gcs_bezier/link/signing.py):
# the tests' keys must not leave files in the user's state directory
os.environ["GCS_BEZIER_STATE_DIR"] = tempfile.mkdtemp(prefix="gcs-bezier-test-state-")
