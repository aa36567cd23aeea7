"""The benchmarks (each a script: ``python bench/NAME.py``) and the live-server harness that the
service benchmark and the service tests share (``bench.live_server``)."""
