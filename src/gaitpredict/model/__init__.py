"""The subject-specific skeleton, written into MJCF from the C0 subject's segment figures."""
