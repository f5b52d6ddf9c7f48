"""A user's run function for ``task = "python"`` sweeps (tests/sweep): raises on run inputs x > 0.9."""


def run(inputs, seed):
    x = inputs["x"]
    if x > 0.9:
        raise RuntimeError(f"x = {x:.3f} is out of this model's range")
    return {"converged": x < 0.5, "steps": int(10 * x), "final_error": x, "reason": "ok"}


def exits_on_run_2(inputs, seed):
    """Ends its worker process (as a segfault in a driver would) on the run with ``inputs["x"]``
    drawn for run 2 of ``test_a_run_that_kills_its_worker_is_a_row``; returns a row otherwise."""
    import os

    if abs(inputs["x"] - float(os.environ["VSERVO_TEST_KILLER_X"])) < 1e-12:
        os._exit(1)
    return {"converged": True, "steps": 1, "final_error": 0.0, "reason": "ok"}


def lost_batch(payload, indices):
    """Stands in for ``run_batch``: a task that fails every time, as a task the cluster keeps losing."""
    raise ConnectionResetError("the connection to the worker was reset")


def sleeps(inputs, seed):
    """Half a second per run: a sweep long enough to be stopped and resumed halfway."""
    import time

    time.sleep(0.5)
    return {"converged": True, "steps": 1, "final_error": 0.0, "reason": "ok"}
