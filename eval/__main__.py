import sys

from neurofuzzy.app.entry import eval

sys.exit(eval())
