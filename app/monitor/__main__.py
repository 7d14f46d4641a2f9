import sys

from app.monitor.cli import main

sys.exit(main())
