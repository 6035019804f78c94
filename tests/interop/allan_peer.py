"""allantools 2024.6 as the peer of strapcal's noise identification and EDF
(tests/station/noise_interop.rs).

Usage: allan_peer.py SAMPLES_FILE M1,M2,... D
Reads the rate-like samples (one per line), and prints one JSON object: for each m, the
lag-1 noise identification of allantools (`autocorr_noise_id(y, m, data_type="freq",
dmax=D)`) and `edf_greenhall(alpha, d=D, m, N=n+1, overlapping=True)` for every alpha.
"""
import contextlib
import io
import json
import sys

import numpy as np
from allantools import ci

y = np.loadtxt(sys.argv[1])
ms = [int(v) for v in sys.argv[2].split(",")]
d = int(sys.argv[3])
out = {"ids": {}, "edf": {}}
# allantools prints its complaints to stdout; only the JSON goes there.
with contextlib.redirect_stdout(io.StringIO()):
    for m in ms:
        try:
            alpha_int, alpha, dd, rho = ci.autocorr_noise_id(y, m, data_type="freq", dmin=0,
                                                             dmax=d)
            out["ids"][str(m)] = [int(alpha_int), float(alpha), int(dd), float(rho)]
        except NotImplementedError:  # fewer than 30 averages
            out["ids"][str(m)] = None
        edfs = {}
        for a in [2, 1, 0, -1, -2, -3, -4]:
            if a + 2 * d <= 1:
                continue
            try:
                edfs[str(a)] = float(ci.edf_greenhall(alpha=a, d=d, m=m, N=len(y) + 1,
                                                      overlapping=True, modified=False))
            except (NotImplementedError, AssertionError):
                # allantools raises for white PM at r <= d and asserts table 2 has no
                # alpha = -4 row (it has, Greenhall 2003 table 2).
                edfs[str(a)] = None
        out["edf"][str(m)] = edfs
print(json.dumps(out))
