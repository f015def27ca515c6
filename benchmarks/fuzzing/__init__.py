"""Seeded fuzzing of the parsers that read outside bytes: one module per parser, shared tally and mutations.

`benchmarks/fuzz_parsers.py` runs them all with many inputs; tests/test_fuzz_parsers.py runs a small
seeded sample of each. Every target counts its inputs into a `Tally` (tally.py): rejected (the
parser's documented rejection), accepted (the parser took the input as valid, and the target's
oracle agreed), crashes (any other exception, or garbage taken as valid) and hangs.
"""
