"""Campaigns: designs of experiments over scenario keys, run as chunks of variants in compiled
loops on worker processes or a Dask cluster (`amt-hil sweep`, docs/campaigns.md). The built-in
campaign files (`*.toml`, `bases/*.toml`) live here beside the code that runs them.

    spec           campaign files (factors, design, bounds), validated
    design         the factor values of every variant, and its noise seed
    variants       a variant as a Scenario (the reference) and many variants as record arrays
    batch          a chunk of variants back to back in one compiled loop
    worker         one chunk -> its rows; the process-level warm-up
    results        rows as a pyarrow table, pass/fail per bound
    engines        local processes or dask.distributed
    sweep          the output folder: manifest, chunks, resume, results.parquet
    report         summary.json and its table, worst cases, plots
    faultcampaign  fault campaigns: kinds x targets x seeds, each variant one HIL run

Imports from `hil.can`, `hil.sim`, `hil.nodes` and `hil.runs` only (docs/architecture.md).
"""
