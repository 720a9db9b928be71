"""What reads results: paired statistics, the claims, merging batches, tables, figures, pages.

Reading order: last, and only if you want to know how a number on a page was made. Nothing here
trains or evaluates a policy, so none of it is in a result's code fingerprint; it imports the
experiment and the toy (to draw them), never the other way round.
"""
