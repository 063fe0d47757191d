"""safety-bench as a library: a frozen protocol (protocol.py), its seeds' overlap rule (seeds.py), the
oracle and blind scorers (scorers.py), the metric definitions (metrics.py), shards (shards.py) run on a
worker pool (pool.py, run.py), the report (report.py), and the run and merge commands (command.py)."""
