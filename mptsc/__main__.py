import sys

from mptsc.cli import main

sys.exit(main())
