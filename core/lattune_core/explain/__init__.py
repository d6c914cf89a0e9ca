"""Explaining a result: what an engineer reads beside the cost J (identifiability of each
parameter, the diagnosis in words, the KPIs and their limits)."""
