"""The method in pure numpy, batch-first: fusion, estimators, termination, safety.

Nothing here imports any other part of eyefuse, and nothing here knows a true camera.
"""
