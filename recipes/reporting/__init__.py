"""The pieces of ``recipes/report.py``, one module per job: collect runs, compute and write
tables, copy and draw figures."""
