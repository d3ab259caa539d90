"""Figures (matplotlib, Agg backend); the numerical modules never import this package."""
