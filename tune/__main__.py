import sys

from neurofuzzy.app.entry import tune

sys.exit(tune())
