import sys

from groundstation.cli.main import main

sys.exit(main())
