"""Wear and creep of the inlay over millions of cycles: laws, the adaptive step loop, results."""
