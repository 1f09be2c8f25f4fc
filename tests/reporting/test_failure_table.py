"""The report's failure table: failure reasons pooled over seeds at the largest dataset size."""

from holodex_cli.reporting.failure_table import failure_table


def cell(seed, policy, algo, demos, train=None, unseen=None):
    sim = {"task": "rotate"}
    for objects, (successes, failures) in (("train", train), ("unseen", unseen)):
        if successes is None:
            continue
        sim[objects] = {"successes": successes, "episodes": 10, **(
            {"failures": failures} if failures is not None else {})}
    return {"id": f"s{seed}-{policy}-{algo}-d{demos}", "seed": seed, "policy": policy,
            "algo": algo, "demos": demos, "sim": sim}


def test_reasons_pooled_over_seeds_at_the_largest_size_most_common_first():
    cells = [
        cell(0, "vinn", "byol", 30, train=(7, {"tipped over": 2, "dropped": 1}),
             unseen=(6, {"timed out": 4})),
        cell(1, "vinn", "byol", 30, train=(8, {"tipped over": 2}), unseen=(None, None)),
        cell(0, "vinn", "byol", 5, train=(0, {"dropped": 10}), unseen=(None, None)),  # not the largest
        cell(0, "teacher", "none", 0, train=(9, {"dropped": 1}), unseen=(None, None)),
        cell(0, "bc", "scratch", 30, train=(0, {"timed out": 10}), unseen=(None, None)),
    ]
    t = failure_table(cells)
    assert t.title == "How closed-loop episodes failed (30 demos)"
    # reason columns: most failed episodes over the table first ("timed out" 14, "tipped over" 4, "dropped" 2)
    assert t.columns == ["method", "objects", "failed / episodes", "timed out", "tipped over", "dropped"]
    assert t.rows[0] == ["VINN (BYOL)", "train", "5/20", "0", "4", "1"]
    assert t.rows[1] == ["VINN (BYOL)", "unseen", "4/10", "4", "0", "0"]
    assert t.rows[2] == ["BC", "train", "10/10", "10", "0", "0"]
    assert t.rows[3] == ["Scripted teacher (privileged, ref.)", "train", "1/10", "0", "0", "1"]
    assert t.records[0] == {"policy": "vinn", "algo": "byol", "objects": "train", "failed": 5,
                            "episodes": 20, "timed_out": 0, "tipped_over": 4, "dropped": 1}
    assert "tipped over" in t.to_markdown()


def test_no_table_without_failure_reasons():
    # a sweep made before failure reasons were kept, or one without sim results
    assert failure_table([cell(0, "vinn", "byol", 30, train=(7, None), unseen=(None, None))]) is None
    assert failure_table([{"id": "x", "seed": 0, "policy": "vinn", "algo": "byol", "demos": 5,
                           "sim": None}]) is None
