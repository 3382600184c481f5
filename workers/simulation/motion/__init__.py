"""Motion imitation: DeepMimic clips, characters that track them, and the tracking task."""
