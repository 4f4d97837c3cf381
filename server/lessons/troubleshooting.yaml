# Troubleshooting: one fault a step, each at t = 1 s on a plate held at 60 deg (closed loop).
# Each step keeps the healthy run for compare, so the fault's run is drawn beside it.
id: troubleshooting
title: Troubleshooting the servo valve
description: Eight faults, one at a time, injected at 1 s while the loop holds 60 deg. Which symptom points to which fault?
steps:
  - title: The healthy valve
    caption: >-
      The reference: the loop takes the plate to 60 deg and holds it; p2 settles near 63 kPa gauge and the current near 19 mA.
      Every next step keeps this run for compare and injects one fault at t = 1 s.
    preset: paper
    clear_compare: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    highlight: {plot: p2}
  - title: A clogged orifice
    caption: >-
      The fixed orifice clogs to 60 % of its diameter over half a second. Less air comes in (Q1 ~ d1^2):
      the controller closes the nozzle gap further (the current triples), yet p2 falls to about 51 kPa
      gauge and the plate sags to about 40 deg.
    keep: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    faults: ["orifice_clog=0.6@1~1.5"]
    highlight: {plot: current, t0: 1, t1: 4}
    question:
      text: The plate sags while the current rises. Which restriction narrowed?
      choices: [The supply orifice d1, The nozzle d2, Neither - the spring weakened]
      answer: 0
      explanation: >-
        A narrower d1 starves the chamber: to hold p2 the controller must close the nozzle (more current).
        A blocked nozzle would raise p2 instead, and the controller would lower the current.
  - title: A leaking chamber
    caption: >-
      A 0.3 mm leak opens from the chamber to ambient: a second vent, with the same flow law as the nozzle.
      p2 drops by what the static balance Q1 = Q2 + Q_leak predicts; the loop pulls the gap shut to compensate.
    keep: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    faults: ["chamber_leak=0.3mm@1"]
    highlight: {plot: p2, t0: 1, t1: 2}
  - title: A blocked nozzle
    caption: >-
      The nozzle's effective diameter falls to half: less air vents, p2 rises. The controller opens the gap
      (less current) down to zero current, and still the plate runs to the open stop: a fully open gap
      cannot vent enough through the smaller nozzle.
    keep: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    faults: ["nozzle_block=0.5@1"]
    highlight: {plot: current}
    question:
      text: After the nozzle blocks, which way does the controller move the current?
      choices: [Up, Down, It stays]
      answer: 1
      explanation: >-
        A smaller nozzle vents less at the same gap, so p2 rises; to bring the plate back the controller
        opens the gap, which is less current on the torque motor (Eq. 1).
  - title: A weak spring
    caption: >-
      The return spring loses half its force, preload included. The same p2 now opens the plate much
      further; the loop cuts the current to zero, but the lowest p2 the valve gives (about 51 kPa gauge)
      still drives the plate to the open stop.
    keep: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    faults: ["spring_weak=0.5@1"]
    highlight: {plot: theta, scene: y}
  - title: A dragging piston
    caption: >-
      The physical preset, with a friction that sticks: the friction grows threefold at 1 s. The piston
      sticks and slips on its way and stops short of 60 deg (about 55 deg); under the paper preset's
      smooth friction the same fault only slows it.
    preset: physical
    clear_compare: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    faults: ["piston_drag=3@1"]
    highlight: {plot: y}
  - title: A falling supply
    caption: >-
      The supply pressure sags by 30 kPa over a second. Q1 falls with p1; the loop closes the gap (the
      current nearly triples), but p2 falls and the plate sags to about 41 deg.
    preset: paper
    clear_compare: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    faults: ["supply_drop=-30kPa@1~2"]
    highlight: {plot: current, t0: 1, t1: 2}
  - title: A stuck torque motor
    caption: >-
      The armature sticks where it is at 1 s: whatever the controller commands, the gap stays. The loop
      is open from then on. Change the setpoint and nothing follows.
    keep: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    faults: ["motor_stuck@1"]
    highlight: {plot: current}
  - title: A drifting angle sensor
    caption: >-
      The angle sensor drifts by 0.5 deg a second from 1 s. The controller holds what the sensor reads,
      so the real plate walks away from 60 deg, and every run looks fine on the controller's screen.
    keep: true
    scenario: {kind: angle_step, target: 60 deg, t_end: 4}
    faults: ["sensor_bias=0.5deg/s@1"]
    highlight: {plot: theta, t0: 1, t1: 4, scene: theta}
    question:
      text: The plate drifts but the controller reports it on target. What is wrong?
      choices: [The spring, The angle sensor, The supply pressure]
      answer: 1
      explanation: >-
        The controller closes the loop on the angle it sees. A biased or drifting sensor shifts the held
        angle by the bias, while the loop's own error stays zero.
