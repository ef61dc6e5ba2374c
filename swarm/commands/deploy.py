"""``swarm deploy credentials``: the files for a run whose router admits only its own parts.

    swarm deploy credentials --agents 8 --out secure/
    swarm deploy credentials --agents 30 --out secure/ --listen tcp/0.0.0.0:7447 \\
        --connect tcp/10.0.0.1:7447
    deploy/make_certs.sh certs/ 30 && \\
        swarm deploy credentials --agents 30 --out secure/ --tls certs/      # TLS, mutual

It writes a usrpwd dictionary (``users.txt``, a random password per part), the router's
json5 (the dictionary plus default-deny access control: each agent may act only as itself)
and one client json5 per part (``world``, ``observer``, ``agent-<i>``) with its
credentials, every file 0600 (:mod:`swarm.net.security`; deploy/README.md says where each
goes). Start each part with ``--zenoh-config <its file>``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "deploy", help="write the credentials and access rules for a secure deployment",
        description="Files for deploying swarm on a network (deploy/README.md).",
    )
    actions = parser.add_subparsers(dest="deploy_command", metavar="WHAT", required=True)
    creds = actions.add_parser(
        "credentials", help="a usrpwd dictionary, the router's config with access control, "
                            "and one client config per part",
        description="Write users.txt, router.json5, world.json5, observer.json5 and "
                    "agent-<i>.json5 (passwords from the secrets module; files 0600).",
    )
    creds.add_argument("--agents", type=int, required=True, metavar="N",
                       help="number of agents: ids 0 to N-1 get credentials")
    creds.add_argument("--out", type=Path, required=True, metavar="DIR",
                       help="directory to write into (created, mode 0700)")
    creds.add_argument("--listen", action="append", metavar="ENDPOINT",
                       help="the router's endpoint; may repeat (default tcp/127.0.0.1:7447, "
                            "tls/ with --tls)")
    creds.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help="where the parts find the router; may repeat (default as --listen)")
    creds.add_argument("--tls", type=Path, metavar="CERT_DIR",
                       help="certificates from deploy/make_certs.sh: TLS with mutual "
                            "authentication on every link")
    creds.add_argument("--force", action="store_true",
                       help="replace credentials already in DIR (running parts lose access)")


def run(args: argparse.Namespace) -> int:
    from swarm.errors import UsageError
    from swarm.net.config import DEFAULT_PORT, _check_endpoint
    from swarm.net.security import DICTIONARY, TlsFiles, part_names, write_credentials

    if args.agents < 1:
        raise UsageError(f"--agents must be 1 or more, got {args.agents}")
    if (args.out / DICTIONARY).exists() and not args.force:
        raise UsageError(f"{args.out} already holds credentials; pass --force to replace them "
                         "(every part then needs its new file)")
    proto = "tls" if args.tls is not None else "tcp"
    listen = [_check_endpoint(e) for e in args.listen or [f"{proto}/127.0.0.1:{DEFAULT_PORT}"]]
    connect = [_check_endpoint(e) for e in args.connect or listen]
    if args.tls is not None:
        missing = [p for part in part_names(args.agents) for p in TlsFiles.in_directory(args.tls, part).missing()]
        if missing:
            raise UsageError(f"--tls {args.tls}: {len(missing)} certificate files missing (first: "
                             f"{missing[0]}); make them with deploy/make_certs.sh {args.tls} {args.agents}")
        if not all(e.startswith("tls/") for e in listen + connect):
            raise UsageError("with --tls every --listen and --connect endpoint must be tls/HOST:PORT")
    try:
        files = write_credentials(args.out, args.agents, listen=listen, connect=connect, tls_dir=args.tls)
    except OSError as exc:
        from swarm.errors import RunError

        raise RunError(f"cannot write the credentials into {args.out}: {exc}") from None
    print(f"wrote {files.dictionary} and {3 + args.agents} configs in {files.directory} (mode 0600):\n"
          f"  swarm router --zenoh-config {files.config('router')}\n"
          f"  swarm world  --zenoh-config {files.config('world')} ...\n"
          f"  swarm agent  --zenoh-config {files.directory}/agent-I.json5 --id I\n"
          f"  swarm watch  --zenoh-config {files.config('observer')}")
    return 0
