"""T3's bundled reference controller (ours, not generated), verified by the same case library.

It follows the contract in prompts/controller.txt and imports only `math`, so it runs in the same
sandbox as any generated controller. Strategy, per step:
- the target is the first waypoint not yet both reached and due; a waypoint reached before its time
  is held (that is also how a dwell, two waypoints at one position, is kept). A due waypoint the robot
  has just gone past (within PASSED, now behind it) counts as reached: it is not chased back;
- speed = distance / time left, aiming to arrive early by the time the turn onto the next leg takes,
  clipped to v_max and to distance / dt (never overshoot in one step), scaled by cos(heading error)
  and zero while facing more than 90 degrees away;
- speed is also kept low enough to turn onto the target: the arc through it at full turn rate has
  radius distance / (2 |sin(heading error)|), and faster than w_max times that the robot would circle
  the target instead of reaching it. Within one full-speed step of the target it moves only once it
  faces it closely enough to land within REACHED / 2, and otherwise turns in place first. It also
  turns in place while the heading error exceeds w_max * distance / v_max: that arc (2 error / w_max)
  would take longer than turning first and driving straight (error / w_max + distance / v_max), as
  for a robot that turns slowly for its speed, and while that arc would bulge more than PASSED off the
  straight line (by distance / 2 * tan(error / 2)) and one step cannot turn the error away;
- turn rate = heading error / dt clipped to w_max (dead-beat in one step when within reach);
- while holding at a waypoint it turns in place toward the next distinct position, so the next leg
  starts aligned (sharp turns, reversals and tight deadlines lose no time to turning).
"""

import math

REACHED = 0.02  # metres: a waypoint closer than this counts as reached
PASSED = 0.1  # metres: a due waypoint this close and behind the robot counts as passed


def _wrap(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Controller:
    def __init__(self, v_max, w_max, dt):
        self.v_max = v_max
        self.w_max = w_max
        self.dt = dt
        self.index = 0

    def control(self, state, t, waypoints):
        x, y, theta = state
        if not waypoints:
            return 0.0, 0.0
        eps = 1e-9
        while self.index < len(waypoints) - 1:
            wx, wy, wt = waypoints[self.index]
            if t + eps >= wt and self._reached_or_passed(wx - x, wy - y, theta):
                self.index += 1
            else:
                break
        tx, ty, tt = waypoints[self.index]
        distance = math.hypot(tx - x, ty - y)
        onward = self._next_heading(waypoints, self.index)
        if distance <= REACHED:
            if onward is None:
                return 0.0, 0.0
            return 0.0, self._turn_toward(onward, theta)
        heading = math.atan2(ty - y, tx - x)
        error = _wrap(heading - theta)
        lead = self.dt
        if onward is not None:
            lead += abs(_wrap(onward - heading)) / self.w_max
        time_left = tt - t - lead
        speed = distance / max(time_left, self.dt)
        speed = min(speed, self.v_max, distance / self.dt)
        sideways = abs(math.sin(error))
        if sideways > 0.0:
            speed = min(speed, self.w_max * distance / (2.0 * sideways))
        if distance < self.v_max * self.dt and distance * sideways > REACHED / 2:
            speed = 0.0
        if abs(error) > self.w_max * distance / self.v_max:
            speed = 0.0
        if abs(error) > self.w_max * self.dt and distance * math.tan(min(abs(error), 1.5) / 2) / 2 > PASSED:
            speed = 0.0
        speed = speed * math.cos(error) if abs(error) < math.pi / 2 else 0.0
        return speed, self._turn_toward(heading, theta)

    def _turn_toward(self, heading, theta):
        rate = _wrap(heading - theta) / self.dt
        return max(-self.w_max, min(self.w_max, rate))

    @staticmethod
    def _reached_or_passed(dx, dy, theta):
        gap = math.hypot(dx, dy)
        if gap <= REACHED:
            return True
        return gap <= PASSED and abs(_wrap(math.atan2(dy, dx) - theta)) > math.pi / 2

    @staticmethod
    def _next_heading(waypoints, index):
        """Heading of the leg that leaves waypoint `index` toward the next different position."""
        px, py, _ = waypoints[index]
        for qx, qy, _ in waypoints[index + 1:]:
            if math.hypot(qx - px, qy - py) > REACHED:
                return math.atan2(qy - py, qx - px)
        return None
