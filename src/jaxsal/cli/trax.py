"""``jaxsal trax``: serve the tracker over TraX (the VOT toolkit's protocol) on stdin/stdout or ``$TRAX_SOCKET``."""

from __future__ import annotations

from jaxsal.cli.common import CLIError, add_param_options, add_tracker_options, chosen_params, config_params

__all__ = ["add_parsers", "COMMANDS"]


def add_parsers(sub) -> None:
    t = sub.add_parser("trax", help="serve the tracker over TraX for the VOT toolkit (needs: pip install 'jaxsal[trax]')",
                       description="A TraX server (vot-trax): the VOT toolkit starts it from trackers.ini "
                                   "(protocol = trax, command = jaxsal trax ...) and sends it frames; "
                                   "see docs/integrations.md.")
    add_tracker_options(t)
    add_param_options(t)
    t.add_argument("--trax-log", metavar="FILE", help="write libtrax's protocol log to FILE")


def cmd_trax(args) -> int:
    chosen = chosen_params(args)
    config, params = config_params(args, chosen=chosen)  # every value checked before the handshake
    try:
        import trax  # noqa: F401 - the optional package

        from jaxsal.toolkits.trax import serve
    except ImportError as exc:
        raise CLIError(f"jaxsal trax needs the vot-trax package ({exc}): pip install 'jaxsal[trax]'") from None
    return serve(args.mode, seed=args.seed, log=args.trax_log or False, n_particles=args.particles,
                 **{k: float(v) for k, v in chosen.values.items()})


COMMANDS = {"trax": cmd_trax}
