"""`amt-hil sweep CAMPAIGN --out DIR`: a campaign of scenario variants (docs/campaigns.md), and
`amt-hil campaigns`: the built-in ones."""
from __future__ import annotations

from hil.cli.parser import UsageError, add_round_params_arg, add_tcu_arg


def add_campaigns(sub) -> None:
    p = sub.add_parser("campaigns", help="list the built-in campaigns", description="List the built-in campaigns.")
    p.set_defaults(func=cmd_campaigns)


def _fault_campaign_path(text: str):
    """The path of `text` (a built-in name or a file) if it is a fault campaign, else None."""
    from pathlib import Path

    from hil.campaigns.spec import _campaign_dir, builtin_campaigns
    from hil.campaigns.faultcampaign import is_fault_campaign

    path = _campaign_dir() / f"{text}.toml" if text in builtin_campaigns() else Path(text)
    return path if path.is_file() and is_fault_campaign(path) else None


def cmd_campaigns(args) -> int:
    from hil.campaigns.spec import builtin_campaigns, load_campaign
    from hil.campaigns.faultcampaign import load_fault_campaign

    rows = []
    for n in builtin_campaigns():
        fpath = _fault_campaign_path(n)
        if fpath is not None:
            fc = load_fault_campaign(fpath, f"{n}.toml")
            rows.append((fc.name, "faults", len(fc.variants), len(fc.bases), fc.description))
        else:
            c = load_campaign(n)
            rows.append((c.name, c.method, c.variants, len(c.bases), c.description))
    width = max(len(r[0]) for r in rows)
    for name, method, variants, bases, description in rows:
        print(f"{name:<{width}}  {method:<14} {variants:>7} variants x {bases} base(s)  {description}")
    return 0


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise UsageError(f"expected a whole number, got {text!r}") from None
    return v


def add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a campaign of scenario variants",
        description="Run a design of experiments (a campaign file or a built-in campaign) on this machine's cores "
        "or a Dask cluster; writes results.parquet, summary.json, worst/ and plots/ into DIR.",
    )
    p.add_argument("campaign", metavar="CAMPAIGN", help="built-in name (see `amt-hil campaigns`) or path to a .toml file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new, or --resume, or --force)")
    p.add_argument("--variants", type=_positive, metavar="N", help="override the campaign's number of variants (lhs, sobol)")
    p.add_argument("--seed", type=_positive, metavar="S", help="override the campaign's seed")
    p.add_argument("--engine", default="local", choices=("local", "dask"), help="local worker processes (default) or dask")
    p.add_argument("--jobs", type=_positive, metavar="N", help="worker processes (default: the core count)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://HOST:8786 (--engine dask)")
    p.add_argument("--chunk", type=_positive, default=None, metavar="N", help="variants per task (default 250)")
    p.add_argument("--resume", action="store_true", help="keep the chunks already in DIR and run the rest")
    p.add_argument("--force", action="store_true", help="replace DIR if it holds a previous sweep")
    add_tcu_arg(p)
    add_round_params_arg(p)
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args) -> int:
    from hil.campaigns.report import format_summary
    from hil.campaigns.spec import load_campaign
    from hil.campaigns.sweep import DEFAULT_CHUNK, run_sweep

    if args.resume and args.force:
        raise UsageError("--resume and --force: choose one")
    fpath = _fault_campaign_path(args.campaign)
    if fpath is not None:
        return _fault_sweep(args, fpath)
    campaign = load_campaign(args.campaign).with_overrides(args.variants, args.seed)
    outcome = run_sweep(campaign, args.out, engine=args.engine, jobs=args.jobs, scheduler=args.scheduler,
                        resume=args.resume, force=args.force, chunk_size=args.chunk or DEFAULT_CHUNK, tcu_variant=args.tcu,
                        round_params=args.round_params)
    import json

    summary = json.loads((outcome.out / "summary.json").read_text())
    print(format_summary(summary))
    rate = f", {outcome.variants_per_s:.0f} variants/s" if outcome.variants_per_s else ""
    print(f"ran {outcome.n_run} of {outcome.n_chunks} chunks in {outcome.wall_s:.1f} s{rate}; "
          f"wrote {args.out}/: results.parquet, summary.json, worst/, plots/, manifest.json")
    return 0


def _fault_sweep(args, path) -> int:
    """A fault campaign (hil.campaigns.faultcampaign): HIL runs on the virtual bus, local cores."""
    from hil.campaigns.faultcampaign import format_coverage, load_fault_campaign, run_fault_campaign

    for opt, given in (("--variants", args.variants), ("--seed", args.seed), ("--resume", args.resume),
                       ("--scheduler", args.scheduler), ("--chunk", args.chunk), ("--round-params", args.round_params)):
        if given:
            raise UsageError(f"{opt}: a fault campaign takes its kinds, targets and seeds from its file (and runs whole)")
    if args.engine != "local":
        raise UsageError("--engine dask: a fault campaign runs HIL runs on this machine's cores (--engine local)")
    from hil.campaigns.spec import builtin_campaigns

    fc = load_fault_campaign(path, f"{args.campaign}.toml" if args.campaign in builtin_campaigns() else args.campaign)
    summary = run_fault_campaign(fc, args.out, jobs=args.jobs, force=args.force, tcu_variant=args.tcu)
    print(format_coverage(summary))
    print(f"ran {summary['variants']} fault variants in {summary['wall_s']:.1f} s; wrote {args.out}/: results.parquet, summary.json")
    return 0
