import sys

from locar.cli.main import main

sys.exit(main())
