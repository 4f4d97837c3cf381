# The dashboard's guided demo ("Guided demo" button): four steps through the paper's model.
id: guided_demo
title: Guided demo
description: The servo valve in four runs - a closed-loop opening, a smaller orifice, the open loop's snap past 67 deg, and a loop that oscillates.
steps:
  - title: Open to 80 deg
    caption: >-
      Closed loop: a PD controller with feed-forward takes the plate from closed to 80 deg.
      Watch the chamber fill (its colour is p2), the piston push the rod l1 and turn the crank l2.
      p2 settles near 62 kPa gauge in about 0.6 s: the paper's response time is this 2 % settling time of p2.
    preset: paper
    clear_compare: true
    scenario: {kind: angle_step, target: 80 deg, t_end: 3}
    highlight: {plot: p2, t0: 0, t1: 0.7, scene: p2}
  - title: A smaller orifice
    caption: >-
      The first run is kept (its colour stays). Now the fixed orifice d1 is 0.5 mm instead of 1 mm:
      less air flows in, the chamber fills more slowly, and the plate needs more than twice as long (see the table).
      The paper: a larger d1 or a smaller V makes the system faster.
    keep: true
    params: {d1: 0.5 mm}
    scenario: {kind: angle_step, target: 80 deg, t_end: 3}
    highlight: {plot: theta}
    question:
      text: The orifice d1 halves. What happens to the time the plate needs to open?
      choices: [It halves, It stays the same, It more than doubles]
      answer: 2
      explanation: >-
        The inflow Q1 scales with the orifice's area, d1 squared: a quarter of the air flows in, so the
        chamber fills far more slowly, even though the static p2 the loop needs is the same.
  - title: Why the open loop snaps past 67 deg
    caption: >-
      Open loop, a constant 24 mA. The pressure that holds the plate peaks (about 64 kPa gauge near 67 deg)
      because the aerodynamic load falls faster than the spring stiffens. Past the peak a constant pressure
      cannot hold the plate: it creeps to about 70 deg, then snaps to the 90 deg stop. Holding 80 deg needs the loop.
    preset: paper
    clear_compare: true
    scenario: {kind: current_step, current: 24 mA, t_end: 4}
    highlight: {plot: theta, scene: theta}
  - title: When the loop oscillates
    caption: >-
      The same controller gains with a chamber of 125 mL instead of 50 mL: the pressure lags more, and the
      loop falls into a limit cycle between about 40 and 90 deg. Stability margins are a real question:
      try V = 75 mL, or change the gains of the controller.
    preset: paper
    params: {V: 125 mL}
    scenario: {kind: angle_step, target: 80 deg, t_end: 4}
    highlight: {plot: theta}
