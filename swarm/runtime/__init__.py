"""The networked runtime: the world, agent and router processes and the launcher that
starts them (docs/protocol.md says what they tell each other on Zenoh)."""
