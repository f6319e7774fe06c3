"""3-D discrete element model of cubic icebergs pushed by an advancing terminus (paper §1.4, §3.4-3.5)."""
