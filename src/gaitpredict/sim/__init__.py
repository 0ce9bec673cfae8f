"""Forward simulation: SPD tracking of the reference curves plus a policy correction."""
