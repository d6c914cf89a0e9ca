"""What a tuned result means: identifiability of each parameter and the diagnosis in words."""
