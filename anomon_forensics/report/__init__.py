"""Report figures (plots.py, no I/O) and the HTML report."""
