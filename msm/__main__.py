import sys

from msm.cli import main

sys.exit(main())
