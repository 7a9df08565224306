import sys

from riskmarl.cli import main

sys.exit(main())
