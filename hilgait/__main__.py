import sys

from hilgait.cli import main

sys.exit(main())
