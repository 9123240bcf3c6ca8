"""Speed against accuracy: the same study as ``rasterkern chart`` (see rasterkern/accuracy.py).

Run from anywhere: ``python tools/accuracy_chart.py --out chart [--quick] [--shininess 8,32]
[--sizes 256,512] [--surfaces sphere,torus] ...`` (``--help`` lists every option). The README's
chart is ``pareto.png`` of a full run, copied to ``tools/readme/accuracy.png``.
"""

from __future__ import annotations

import sys

from rasterkern.cli import main

if __name__ == "__main__":
    sys.exit(main(["chart", *sys.argv[1:]]))
