"""FPS matrix of the full pipeline (thesis Table 5.2): refinement x resolution x tracked objects.

    python benchmarks/fps_matrix.py                                    # full matrix, classical tracker
    python benchmarks/fps_matrix.py --refine none,auto --resolutions 640x360 --objects 1,2 --frames 10
    python benchmarks/fps_matrix.py --tracker sam2 --random-weights --device cuda

A thin wrapper over ``stereotrack bench`` (same flags): prints the markdown tables, or JSON with --json.
"""

from __future__ import annotations

import sys

from stereotrack.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
