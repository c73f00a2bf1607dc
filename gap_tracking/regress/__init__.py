"""Bag-based regression suites (``gap-tracking regress``): suite files, runs, reports.

``suite`` reads and checks a suite file; ``runner`` runs its cases (offline or
through the node graph, cached, in parallel or on a Dask cluster);
``report`` prints the table and writes the JSON and JUnit reports.
"""
