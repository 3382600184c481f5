"""What the algorithms share: the interface to the trial loop, and observation statistics."""
