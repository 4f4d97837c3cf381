# The paper's three studies: the orifice d1 (n held), the chamber volume V, the gas temperature T2.
id: paper_studies
title: The paper's three studies
description: How d1, V and T2 change the response of p2 after the feed-forward step to 80 deg (the paper's figures).
steps:
  - title: The orifice d1 (n held)
    caption: >-
      d1 from 0.25 to 1.25 mm, the nozzle scaled with it so that the throttling ratio n stays the same: the
      static p2 is the same, only the flow's size changes. A larger orifice fills the chamber faster.
    preset: paper
    run: study
    study: sweep_d1
    question:
      text: With n held, what does a larger d1 change?
      choices: [The final p2, How fast p2 gets there, Both]
      answer: 1
      explanation: >-
        Holding n keeps the ratio of the two restrictions, so the static balance Q1 = Q2 and its p2 stay; the
        larger flows fill the same volume faster.
  - title: The chamber volume V
    caption: >-
      V from 25 to 125 mL: the same flows fill a larger volume more slowly (Eq. 7: dp2/dt = R T2 / V (Q1 - Q2)).
    preset: paper
    run: study
    study: sweep_V
  - title: The gas temperature T2
    caption: >-
      T2 from 30 to 230 degC: a hotter gas fills faster in pressure (R T2 / V) but flows less mass
      (1 / sqrt(R T)); the net is a faster response at higher temperature.
    preset: paper
    run: study
    study: sweep_T2
