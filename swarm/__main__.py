"""``python -m swarm``: the same as the ``swarm`` command."""

if __name__ == "__main__":
    try:
        from swarm.cli import main
    except KeyboardInterrupt:  # Ctrl-C while the command line itself loads
        import sys

        print("swarm: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    raise SystemExit(main())
