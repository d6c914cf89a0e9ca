"""Explaining a result: what an engineer reads beside the cost J."""
