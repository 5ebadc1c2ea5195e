import sys

from minisim.console import main

sys.exit(main())
