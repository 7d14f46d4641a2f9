import sys

from app.pose.cli import main

sys.exit(main())
