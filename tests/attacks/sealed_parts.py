"""A test helper shared by the label-part tests of the detector and the pair detector."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from attacks.detector_training import LABEL_RECORD, RECORD_DIGEST_KEY, _record_digest


def reseal(path: Path) -> None:
    """Record the current bytes of the label part ``path`` in its directory's labelling record, as a writer would
    (tests that edit a part on purpose, to reach the checks behind the digest)."""
    record_path = path.parent / LABEL_RECORD
    parts = json.loads(record_path.read_text())["parts"]
    parts[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
    record = {"parts": parts}
    record_path.write_text(json.dumps({**record, RECORD_DIGEST_KEY: _record_digest(record)}))
