import sys

from stereotrack.sweep.cli import main

sys.exit(main())
