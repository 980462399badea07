import sys

from rearrange_drake.cli import main

sys.exit(main())
