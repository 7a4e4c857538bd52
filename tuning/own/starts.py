"""Write the carried start sets of the tuning studies in this folder (run from the repository root):

    python tuning/own/starts.py

- ``start_backstepping.toml``: Table 6.3 (the canonical study's start, tuning/backstepping.toml)
  carried from the thesis cylinder to ``cylinder.toml`` by :func:`pneucas.gains.carried`
  (k1, k2, k3 in 1/s: unchanged; the model compensation's k_sm by 1/v_s).
- ``start_dabsmc.toml``: the hand-tuned final stage (``pneucas/data/gains/dabsmc_hand.toml``)
  carried likewise, with the micro-damping path of the friction estimate switched off
  (initial ``sigma1_hat = 0``, ``sigma12_hat = sigma2``, ``gamma1 = 1e3``): see README.md,
  "Why the DAB-SMC start estimates no sigma1".  No gain rule can do that: the z1 observer's
  loop rate is the seal's own ``sigma0 |v|/F(v)``.
"""

from pathlib import Path

from pneucas.gains import Gains, carried, save_gains, shipped
from pneucas.params import Params, load

HERE = Path(__file__).resolve().parent
THESIS, OWN = Params.canonical(), load(HERE / "cylinder.toml")
GAMMA1_FROZEN = 1e3
"""sigma1_hat' = e2 (|v|/g) z1/(gamma1 M): at 1e3 it moves < 1e-4 N s/m over a 20 s run here."""


def main():
    b = carried(shipped("backstepping", "thesis"), THESIS, OWN)
    save_gains(Gains(b.controller, b.values, b.options, label="Table 6.3 carried to tuning/own/cylinder.toml"),
               HERE / "start_backstepping.toml")
    d = carried(shipped("dabsmc", "hand"), THESIS, OWN)
    save_gains(Gains(d.controller, d.values | {"gamma1": GAMMA1_FROZEN}, d.options,
                     {"sigma1_hat": 0.0, "sigma12_hat": OWN.sigma2},
                     label="dabsmc_hand carried to tuning/own/cylinder.toml; sigma1 not estimated (sigma1_hat = 0)"),
               HERE / "start_dabsmc.toml")


if __name__ == "__main__":
    main()
