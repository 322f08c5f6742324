"""Batched, exact curves over candidate commands: CFAM energies and SFAM dissimilarities."""
