"""Everything swarm says on Zenoh: the session configuration, the key expressions and the
messages (see docs/protocol.md). Only :mod:`swarm.net.config` imports zenoh, and only when a
configuration is built, so the message code stays usable by tools that do not have it."""
