"""A user's run function for ``task = "python"`` sweeps (tests/sweep): raises on run inputs x > 0.9."""


def run(inputs, seed):
    x = inputs["x"]
    if x > 0.9:
        raise RuntimeError(f"x = {x:.3f} is out of this model's range")
    return {"converged": x < 0.5, "steps": int(10 * x), "final_error": x, "reason": "ok"}
