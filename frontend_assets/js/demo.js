/* The guided demo: the shipped lesson "guided_demo" (server/lessons/guided_demo.yaml), played by
 * lessons.js; Back and Next walk the lesson on show. */
import { S } from "./state.js";
import { lessonGo } from "./lessons.js";

export const DEMO_LESSON = "guided_demo";

export async function demoGo(i) {
  await lessonGo(S.lessonId || DEMO_LESSON, i);
}
