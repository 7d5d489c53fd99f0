"""Applications built on the library: the robustness sweep (``qpflip sweep``) and its files."""
