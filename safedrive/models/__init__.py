"""The networks: the actor and the critics (MLP or ego-attention), for the agents and the trained policies."""
