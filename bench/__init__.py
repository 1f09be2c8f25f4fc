"""Benchmarks, one script per stage (run as ``python bench/NAME.py``); ``_fixtures.py`` holds the
synthetic inputs they build, which the tests share."""
