import sys

from neurofuzzy.cli import train_main

sys.exit(train_main())
