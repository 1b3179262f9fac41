"""The environment: highway-env facts, the TorchRL env factory, and the simulator backends behind one protocol."""
