"""The design ladder and its programs: Algorithm 1, the block-diagonal, rate, min-variance and
factor-width SDPs, the searches over them, and the run that records their steps."""
