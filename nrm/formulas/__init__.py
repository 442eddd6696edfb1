"""Closed forms of the seed paper: eq. (13), (20)-(22) and the load-repetition
relation."""
