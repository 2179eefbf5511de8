"""Read a run's log into numpy columns and a pyarrow table (and pandas, where installed).

    python examples/read_log.py runs/example.mcap
"""

import argparse

import numpy as np
import pyarrow.compute as pc

import torobo_sim


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("log", help="a run's .mcap file")
    args = p.parse_args(argv)

    log = torobo_sim.read_run(args.log)           # numpy columns, one row per network step
    print(f"{len(log)} steps; run metadata keys: {', '.join(sorted(log.run))}")
    print("fields:", ", ".join(f"{name}{list(values.shape[1:]) or ''}" for name, values in log.steps.items()))

    # numpy: mean excess torque per regime (high w vs low w) during interaction
    s = log.steps
    reg = log.run["regulation"]
    high = s["w"] >= np.sqrt(reg["w_high"] * reg["w_low"])
    inter = s["phase"] == "interaction"
    for label, mask in (("high w", high & inter), ("low w", ~high & inter)):
        value = s["excess_torque"][mask].mean() if mask.any() else float("nan")
        print(f"  interaction, {label}: {mask.sum()} steps, mean excess torque {value:.2f} N*m")

    # pyarrow: the same columns as a table (vectors as fixed-size lists), the run record in its metadata
    table = log.to_arrow()
    print(f"pyarrow table: {table.num_rows} rows x {table.num_columns} columns; "
          f"max human force {pc.max(table['human_force']).as_py():.1f} N")
    print("latent states:", {k: v.shape for k, v in log.states.items()})
    try:  # pandas is not a dependency of torobo_sim: without it, to_pandas() says so in one line
        frame = log.to_pandas()
    except torobo_sim.UserError as e:
        print(e)
    else:
        print(frame[["step", "phase", "w", "recon_error_avg", "excess_torque"]].describe())
    return table


if __name__ == "__main__":
    main()
