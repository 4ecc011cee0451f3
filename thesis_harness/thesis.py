"""The thesis's own numbers (Tables 3.2, 3.4, 3.5 and 4.2 of *Learning to Generalise through Features*), copied verbatim.

Keys are ``"<test>|<experiment>|<lambda>"``; values are the four indicator cells (success
rate, execution trace, block displacement, displacement in successful runs), each
"mean ± RSE%" as printed there (2000 trials per row). The thesis does not state the unit
of its block displacement; ours is metres summed over the surrounding blocks.
"""
from __future__ import annotations

from fractions import Fraction

THESIS_ROWS: dict[str, list[str]] = \
{'pick 3 on 2|none in obs|0': ['0.8020 ± 2.18%', '4.9175 ± 1.54%', '1.0264 ± 2.18%', '0.9953 ± 2.43%'],
 'pick 3 on 2|sens, no gr|0': ['0.8905 ± 1.54%', '13.1715 ± 3.46%', '0.4061 ± 6.03%', '0.4252 ± 6.14%'],
 'pick 3 on 2|sens|0': ['0.8295 ± 1.99%', '12.4740 ± 3.83%', '0.2832 ± 6.96%', '0.3031 ± 7.29%'],
 'pick 3 on 2|sens|1/25': ['0.7165 ± 2.76%', '14.1890 ± 0.60%', '0.5665 ± 4.01%', '0.5957 ± 4.73%'],
 'pick 3 on 3|all in obs|0': ['0.9475 ± 1.03%', '4.7490 ± 4.02%', '1.1409 ± 2.86%', '1.1724 ± 2.79%'],
 'pick 3 on 3|all in obs|1/16': ['0.6385 ± 3.30%', '5.7895 ± 8.62%', '1.0017 ± 3.51%', '1.0118 ± 4.13%'],
 'pick 3 on 3|all in obs|1/25': ['0.6450 ± 3.26%', '6.6755 ± 8.20%', '0.8426 ± 4.00%', '0.9022 ± 4.62%'],
 'pick 3 on 3|all in obs|1/36': ['0.9150 ± 1.33%', '9.4805 ± 3.93%', '1.0337 ± 3.21%', '1.1005 ± 3.03%'],
 'pick 3 on 3|none in obs|0': ['0.9280 ± 1.22%', '5.0420 ± 1.53%', '1.3521 ± 1.96%', '1.3430 ± 2.03%'],
 'pick 3 on 3|none in obs|1/16': ['0.4515 ± 4.83%', '2.0190 ± 1.85%', '0.7417 ± 4.02%', '0.5884 ± 8.46%'],
 'pick 3 on 3|none in obs|1/25': ['0.4025 ± 5.34%', '3.1970 ± 9.11%', '0.9162 ± 3.44%', '0.8642 ± 6.41%'],
 'pick 3 on 3|none in obs|1/36': ['0.9440 ± 1.07%', '3.9535 ± 0.48%', '1.2387 ± 2.52%', '1.2234 ± 2.63%'],
 'pick 3 on 3|sens, no gr|0': ['0.9835 ± 0.57%', '9.2715 ± 2.17%', '0.8409 ± 4.10%', '0.8373 ± 4.16%'],
 'pick 3 on 3|sens|0': ['0.9940 ± 0.34%', '4.3355 ± 1.70%', '0.9912 ± 3.42%', '0.9894 ± 3.44%'],
 'pick 3 on 3|sens|1/25': ['0.8910 ± 1.54%', '4.1590 ± 2.17%', '1.0501 ± 3.26%', '1.0447 ± 3.47%'],
 'pick 3 on 4|none in obs|0': ['0.9160 ± 1.33%', '5.0180 ± 1.55%', '1.6756 ± 2.04%', '1.6835 ± 2.12%'],
 'pick 3 on 4|sens, no gr|0': ['0.1290 ± 11.40%', '35.3165 ± 1.35%', '0.2623 ± 10.87%', '1.4585 ± 7.09%'],
 'pick 3 on 4|sens|0': ['0.7660 ± 2.43%', '15.7885 ± 3.86%', '1.0557 ± 4.20%', '1.2356 ± 4.02%'],
 'pick 3 on row|none in obs|0': ['0.8995 ± 1.47%', '4.9850 ± 1.53%', '0.4477 ± 3.19%', '0.4404 ± 3.27%'],
 'pick 3 on row|sens|0': ['0.7675 ± 2.41%', '10.3915 ± 4.32%', '0.2562 ± 4.29%', '0.2800 ± 4.64%'],
 'pick 3 on row|sens, no gr|0': ['0.1585 ± 10.09%', '22.6970 ± 2.99%', '0.2579 ± 7.33%', '0.2358 ± 16.54%'],
 'place 4 on 1|sens, relative|0': ['0.7685 ± 2.41%', '20.8295 ± 2.12%', '0.0061 ± 24.59%', '0.0065 ± 9.23%'],
 'place 4 on 2|sens, absolute|0': ['0.5675 ± 3.82%', '28.1225 ± 1.84%', '0.0021 ± 38.10%', '0.0023 ± 13.04%'],
 'place 4 on 2|sens, relative, no gr|0': ['0.7650 ± 2.43%', '13.9785 ± 3.71%', '0.0134 ± 32.09%', '0.0092 ± 8.70%'],
 'place 4 on 2|sens, relative|0': ['0.8920 ± 1.52%', '13.4160 ± 1.82%', '0.0081 ± 8.64%', '0.0086 ± 8.14%'],
 'place 4 on 3|none in obs, absolute|0': ['0.0350 ± 23.14%', '39.0750 ± 0.59%', '0.3873 ± 0.59%', 'N/A'],
 'place 4 on 3|sens, absolute|0': ['0.9190 ± 1.27%', '9.4490 ± 2.83%', '0.0057 ± 7.02%', '0.0057 ± 7.02%'],
 'place 4 on 3|sens, relative, no gr|0': ['0.9140 ± 1.35%', '9.6740 ± 2.63%', '0.0125 ± 31.20%', '0.0081 ± 9.88%'],
 'place 4 on 3|sens, relative|0': ['0.9110 ± 1.37%', '10.9650 ± 1.40%', '0.0134 ± 29.85%', '0.0094 ± 7.45%'],
 'place 4 on 4|all in obs, absolute|0': ['0.9880 ± 0.49%', '5.5845 ± 0.80%', '0.0066 ± 6.06%', '0.0065 ± 6.15%'],
 'place 4 on 4|none in obs, absolute|0': ['0.9955 ± 0.29%', '5.8480 ± 0.51%', '0.0062 ± 4.84%', '0.0062 ± 4.84%'],
 'place 4 on 4|sens, absolute|0': ['0.9800 ± 0.62%', '5.8230 ± 1.26%', '0.0109 ± 14.68%', '0.0102 ± 5.88%'],
 'place 4 on 4|sens, relative, no gr|0': ['0.9310 ± 1.19%', '8.6985 ± 1.82%', '0.0158 ± 36.08%', '0.0082 ± 24.39%'],
 'place 4 on 4|sens, relative|0': ['0.9105 ± 1.37%', '9.9375 ± 1.74%', '0.0317 ± 29.34%', '0.0115 ± 13.04%'],
 'place 4 on 5|sens, absolute|0': ['0.4610 ± 4.75%', '16.7880 ± 3.76%', '0.6122 ± 5.72%', '0.0231 ± 21.21%'],
 'place 4 on 5|sens, relative, no gr|0': ['0.9350 ± 1.16%', '8.7625 ± 1.72%', '0.0107 ± 41.12%', '0.0056 ± 12.50%'],
 'place 4 on 5|sens, relative|0': ['0.8950 ± 1.50%', '9.5035 ± 2.24%', '0.0547 ± 25.41%', '0.0117 ± 13.68%'],
 'place 4 on 6|sens, relative, no gr|0': ['0.9290 ± 1.22%', '8.9585 ± 1.86%', '0.0125 ± 42.40%', '0.0047 ± 14.89%'],
 'place 4 on 6|sens, relative|0': ['0.8460 ± 1.87%', '10.2285 ± 3.04%', '0.1385 ± 17.98%', '0.0092 ± 17.39%'],
 'place 4 on 7|sens, relative, no gr|0': ['0.9090 ± 1.39%', '9.3090 ± 2.08%', '0.0202 ± 42.57%', '0.0034 ± 11.76%'],
 'place 4 on 7|sens, relative|0': ['0.7360 ± 2.62%', '12.3020 ± 3.69%', '0.3270 ± 12.11%', '0.0105± 30.48%'],
 'place 4 on 8|sens, relative, no gr|0': ['0.8915 ± 1.53%', '9.2815 ± 2.08%', '0.0212 ± 47.17%', '0.0045 ± 24.44%'],
 'place 4 on 8|sens, relative|0': ['0.5940 ± 3.62%', '16.5120 ± 3.68%', '0.7493 ± 7.74%', '0.0124 ± 39.52%'],
 'place 4 on 9|sens, relative, no gr|0': ['0.8305 ± 1.99%', '9.8760 ± 2.27%', '0.0263 ± 43.35%', '0.0050 ± 10.00%']}


def lam_key(lam: float) -> str:
    """λ as the thesis writes it: 0, 1/16, 1/25, ..."""
    if lam == 0:
        return "0"
    f = Fraction(lam).limit_denominator(100)
    return f"{f.numerator}/{f.denominator}"


def reward_setting(lam: float, chi: str | None = None) -> str:
    """How a row's eq. 3.8 was set, for a table: ``λ=0``, ``λ=1/36, chi=position`` (chi only where λ > 0, the only
    place it weighs, and only where the row records it)."""
    return f"λ={lam_key(lam)}" + (f", chi={chi}" if lam and chi else "")


def thesis_row(test: str, label: str, lam: float = 0.0) -> list[str] | None:
    """The thesis's cells for this test and experiment, or None when it reports none."""
    return THESIS_ROWS.get(f"{test}|{label}|{lam_key(lam)}")


# Table 4.2: (policy, initial distance) -> (initial latent distance, final latent distance), "mean ± spread"
THESIS_TABLE_4_2: dict[tuple[str, float], tuple[str, str]] = {
    ("kuka vanilla, hand-crafted", 1.0): ("5.4433 ± 0.0087", "13.9479 ± 0.194"),
    ("kuka vanilla, hand-crafted", 2.0): ("9.3228 ± 0.0231", "13.8247 ± 0.1894"),
    ("kuka vanilla, hand-crafted", 4.0): ("11.9968 ± 0.0482", "13.9264 ± 0.2001"),
    ("kuka vanilla, hand-crafted", 5.0): ("10.8223 ± 0.0755", "13.7759 ± 0.186"),
    ("kuka action, state-similarity", 1.0): ("2.2731 ± 0.0076", "1.0240 ± 0.0521"),
    ("kuka action, state-similarity", 2.0): ("3.8930 ± 0.0106", "1.0638 ± 0.0536"),
    ("kuka action, state-similarity", 4.0): ("5.4525 ± 0.0169", "1.1039 ± 0.0495"),
    ("kuka action, state-similarity", 5.0): ("5.5911 ± 0.0593", "1.1809 ± 0.0602"),
    ("reacher action, state-similarity", 30.0): ("3.1514 ± 0.0424", "0.1612 ± 0.0091"),
    ("reacher action, state-similarity", 80.0): ("3.4921 ± 0.0560", "0.4325 ± 0.1119"),
    ("reacher action, state-similarity", 100.0): ("3.4881 ± 0.0321", "1.3341 ± 0.1736"),
    ("reacher action, state-similarity", 120.0): ("3.2542 ± 0.0616", "1.7583 ± 0.1657"),
    ("reacher action, state-similarity", 160.0): ("3.4453 ± 0.0605", "2.3935 ± 0.1044"),
}
"""The thesis did not report ``vanilla, state-similarity`` (it "did not converge") nor any success rate."""


THESIS_TRAINING_TIMES: dict[str, dict[str, str]] = {
    "3.1": {"none in obs, absolute": "42m 39s", "all in obs, absolute": "41m 38s", "sens, absolute": "2h 17m 26s",
            "sens, relative": "29m 42s", "sens, relative, no gr": "31m 16s"},
    "3.3": {"none in obs|0": "26m 51s", "none in obs|1/16": "39m 35s", "all in obs|0": "51m 2s",
            "all in obs|1/16": "1h 8m 17s", "sens|0": "2h 1m 12s", "sens, no gr|0": "1h 58m 11s"},
    "4.1": {"kuka vanilla, hand-crafted": "1h 25m 44s", "kuka vanilla, state-similarity": "1h 24m 52s",
            "kuka action, state-similarity": "1h 10m 19s", "reacher vanilla, state-similarity": "1h 23m 06s",
            "reacher action, state-similarity": "1h 25m 57s"},
}
"""Tables 3.1, 3.3 and 4.1: the training time of each policy, by its experiment name (Table 3.3 also by λ). The
thesis trained on an AWS m5.24xlarge (48 cores, Chapter 3) and a c5.9xlarge (36 vCPUs, Chapter 4)."""
THESIS_MACHINES = {"3.1": "48 cores", "3.3": "48 cores", "4.1": "36 vCPUs"}
