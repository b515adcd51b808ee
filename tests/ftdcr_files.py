"""Where the FTDCR v4's recordings and contiplan's files for that robot are, for the tests of
the real robot; the recordings sit beside the project (shared/), and their tests skip
without them."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "opencr-ftdcr-v4"
FTDCR = ROOT / "examples" / "scenarios" / "ftdcr-v4.toml"
FTDCR_MAP = ROOT / "examples" / "scenarios" / "ftdcr-v4-map.toml"
needs_shared = pytest.mark.skipif(
    not all((SHARED / name).is_file() for name in ("train.csv", "val.csv", "tendon_pull.csv")),
    reason=f"the FTDCR v4 recordings are not beside the project ({SHARED})",
)
