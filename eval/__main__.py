import sys

from neurofuzzy.cli import eval_main

sys.exit(eval_main())
