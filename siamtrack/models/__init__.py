"""Siamese tracker networks assembled from backbones and heads."""
