import sys

from neurofuzzy.app.entry import train

sys.exit(train())
