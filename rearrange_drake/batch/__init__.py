"""Many runs on an engine (a local process pool, or Ray), each result appended to
results.jsonl as it finishes, a stopped batch resumed where it stopped.

- `runs`: what a batch runs (`RunSpec`: a run's scenario as raw data, its key) from files,
  random tables and --grid items;
- `task`: one run in a worker (`execute`), its figures;
- `engines`: `LocalEngine` (spawned processes) and `RayEngine`;
- `results`: results.jsonl, appended whole line by line;
- `runner`: `run_batch`, retries, lost workers, resume;
- `summary`: bench e2e's metrics and targets over the runs, the benchmark JSON;
- `command`: `rearrange-drake batch`.

`bench e2e` is a batch of the shipped scenarios and random tables.
"""
