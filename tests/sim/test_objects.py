import pytest

from holodex_cli.errors import UsageError
from holodex_cli.sim.objects import ObjectSpec, select_objects
from holodex_cli.sim.tasks import get_task, task_names


@pytest.mark.parametrize("name", task_names())
def test_catalogues_have_train_and_new_objects(name):
    cat = get_task(name).catalogue
    train = select_objects(cat, "train", name)
    unseen = select_objects(cat, "unseen", name)
    assert train and unseen and not set(train) & set(unseen)
    assert set(select_objects(cat, "all", name)) == set(cat)
    # every unseen object differs from each training object in shape, size or colour
    for u in unseen:
        assert all((u.shape, u.size, u.rgba) != (t.shape, t.size, t.rgba) for t in train)
    assert len({o.name for o in cat}) == len(cat)


def test_named_selection_and_errors():
    cat = get_task("touch").catalogue
    picked = select_objects(cat, "blue-cube,green-ball", "touch")
    assert [o.name for o in picked] == ["blue-cube", "green-ball"]
    with pytest.raises(UsageError, match="no object 'pink-elephant'.*train, unseen, all"):
        select_objects(cat, "pink-elephant", "touch")
    with pytest.raises(UsageError, match="`objects` is empty"):
        select_objects(cat, " , ", "touch")


def test_object_json_round_trip():
    o = get_task("spin").catalogue[0]
    assert ObjectSpec.from_json(o.to_json()) == o


def test_unknown_task():
    assert task_names() == ["can-spin", "rotate", "spin", "touch"]
    with pytest.raises(UsageError, match="unknown task 'juggle'; tasks: can-spin, rotate, spin, touch"):
        get_task("juggle")
