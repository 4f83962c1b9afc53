"""What every part of the capture reader shares."""

from __future__ import annotations

import numpy as np


class CaptureError(ValueError):
    """A capture that cannot be honoured; the message names the file and the key."""


def describe(shape, dtype):
    return f"{' x '.join(str(v) for v in shape)} {np.dtype(dtype).name}"


