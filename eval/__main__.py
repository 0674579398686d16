import sys

try:  # a Ctrl-C while torch and the package are imported: one line, exit 130, no traceback
    from neurofuzzy.cli import eval_main
except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(eval_main())
