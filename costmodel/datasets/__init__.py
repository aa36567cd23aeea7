"""Third-party data sets turned into Terrex runs: the public Pioneer 3AT traversal runs."""
