"""Where the real PartNet-Mobility sample folders are: `../shared/partnet-mobility-samples` beside the checkout
(as on developer machines and CI), or $FLEXBENCH_SAMPLES. Missing samples fail the tests that need them."""

import os
from pathlib import Path

SAMPLES = Path(os.environ.get("FLEXBENCH_SAMPLES", Path(__file__).resolve().parents[2] / "shared" / "partnet-mobility-samples"))
assert (SAMPLES / "7179" / "mobility.urdf").is_file(), f"PartNet-Mobility samples not found at {SAMPLES}"
OVEN_7179 = SAMPLES / "7179"
REMOTE_100809 = SAMPLES / "100809"
