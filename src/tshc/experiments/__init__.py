"""Reproductions of the paper's experiments (``tshc reproduce ...``)."""
