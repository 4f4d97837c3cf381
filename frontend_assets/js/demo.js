/* The guided demo. */
import { $, S } from "./state.js";
import { resetController, setParam, setPreset, setScenario } from "./panel.js";
import { clearCompare, keepRun, runNow } from "./runs.js";

export const DEMO = [
  { title: "Open to 80 deg", caption: "Closed loop: a PD controller with feed-forward takes the plate from closed to 80 deg. " +
      "Watch the chamber fill (its colour is p2), the piston push the rod l1 and turn the crank l2. " +
      "p2 settles near 62 kPa gauge in about 0.6 s: the paper's response time is this 2 % settling time of p2.",
    apply() { clearCompare(); setPreset("paper"); resetController(); setScenario("angle_step", 80, 3); } },
  { title: "A smaller orifice", caption: "The first run is kept (its colour stays). Now the fixed orifice d1 is 0.5 mm instead of 1 mm: " +
      "less air flows in, the chamber fills more slowly, and the plate needs more than twice as long (see the table). " +
      "The paper: a larger d1 or a smaller V makes the system faster.",
    apply() { if (S.run) keepRun(); setParam("d1", "0.5"); setScenario("angle_step", 80, 3); } },
  { title: "Why the open loop snaps past 67 deg", caption: "Open loop, a constant 24 mA. The pressure that holds the plate peaks " +
      "(about 64 kPa gauge near 67 deg) because the aerodynamic load falls faster than the spring stiffens. Past the peak a " +
      "constant pressure cannot hold the plate: it creeps to about 70 deg, then snaps to the 90 deg stop. Holding 80 deg needs the loop.",
    apply() { clearCompare(); setPreset("paper"); resetController(); setScenario("current_step", 24, 4); } },
  { title: "When the loop oscillates", caption: "The same controller gains with a chamber of 125 mL instead of 50 mL: the pressure " +
      "lags more, and the loop falls into a limit cycle between about 40 and 90 deg. Stability margins are a real question: " +
      "try V = 75 mL, or change the gains of the controller.",
    apply() { setPreset("paper"); resetController(); setParam("V", "125"); setScenario("angle_step", 80, 4); } },
];

export async function demoGo(i) {
  if (i < 0 || i >= DEMO.length) return;
  S.demo = i;
  const st = DEMO[i];
  $("#demo").hidden = false;
  $("#demo-title").textContent = st.title;
  $("#demo-step").textContent = `step ${i + 1} / ${DEMO.length}`;
  $("#demo-caption").textContent = st.caption;
  $("#demo-prev").disabled = i === 0;
  $("#demo-next").disabled = i === DEMO.length - 1;
  $("#speed").value = "0.5";
  st.apply();
  await runNow({ play: true });
  $("#demo").dataset.done = String(i + 1);
}
