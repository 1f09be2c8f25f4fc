from tests.thread_counts import _restore_thread_counts  # noqa: F401 (autouse fixture)
