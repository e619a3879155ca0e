"""The benchmark suite (`sea bench`, `tools/bench.py`): one module per figure of issue 10.

codec (codec vs cantools), law (TFOB + PD + safety vs numpy scalars), loop (work, lateness and
misses vs a bare loop, highest rate, the GIL and the API), simspeed (lockstep speed), busload,
memory (RSS of the daemon process); suite runs them and writes JSON and markdown.
"""
