"""Report writers: results as markdown tables (:mod:`.tables`), the comparisons that the evaluation
states with their numbers (:mod:`.comparisons`), and figures (:mod:`.figures`)."""
