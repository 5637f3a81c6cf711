"""Analytic benchmark problems of the contact model (verification against closed-form solutions)."""
