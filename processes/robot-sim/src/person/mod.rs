//! The scripted person of the simulated cell: puts the scenario's objects on the pickup table
//! (all at once, or one after another whenever the table is empty), takes an object the robot
//! presents at the handover pose by pulling with more than 15 N along the tool axis after a
//! reaction time, and answers the supervisor's "tray cleared by hand?" request.
//!
//! The person only decides; the cell ([`crate::cell`]) applies the decisions to the world.

use nalgebra::{Isometry3, Vector3};

/// How the person puts the objects on the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placing {
    /// Every object is on the table from the start.
    AllAtOnce,
    /// One object; the next one `reaction_s` after the table became empty.
    OneByOne,
}

/// The person's script.
#[derive(Debug, Clone, PartialEq)]
pub struct PersonParams {
    pub placing: Placing,
    /// Reaction time before placing the next object or pulling at the handover (s).
    pub reaction_s: f64,
    /// Pull force along the tool axis once the reaction time is over (N); > 15 N so the robot's
    /// guard notices it.
    pub pull_force_n: f64,
    /// Time to ramp the pull up to its full force (s).
    pub pull_ramp_s: f64,
    /// The handover pose (base frame).
    pub t_base_handover: Isometry3<f64>,
    /// The TCP counts as "at the handover" within this distance (m)...
    pub handover_radius_m: f64,
    /// ... and below this speed (m/s).
    pub still_speed_mps: f64,
    /// Answer to "tray cleared by hand?".
    pub clears_tray: bool,
}

impl PersonParams {
    /// Defaults with the handover pose of `[cell]`.
    pub fn from_config(cfg: &rt_config::Config) -> PersonParams {
        PersonParams {
            placing: Placing::AllAtOnce,
            reaction_s: 1.0,
            pull_force_n: 20.0,
            pull_ramp_s: 0.3,
            t_base_handover: cfg.cell.t_base_handover.isometry(),
            handover_radius_m: 0.05,
            still_speed_mps: 0.02,
            clears_tray: true,
        }
    }
}

/// What the person does in a cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PersonAction {
    /// Nothing.
    None,
    /// Put the next pending object on the table.
    PlaceNext,
    /// Pull at the held object with this force on the robot (base frame, at the TCP).
    Pull { force_base_n: Vector3<f64> },
}

/// What the person sees of the cell.
#[derive(Debug, Clone, Copy)]
pub struct PersonView<'a> {
    pub robot_time_s: f64,
    pub t_base_tool: &'a Isometry3<f64>,
    pub tcp_speed_mps: f64,
    /// The robot holds an object.
    pub robot_holds: bool,
    /// Objects on the pickup table.
    pub objects_on_table: usize,
    /// Objects not yet placed.
    pub objects_pending: usize,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Idle,
    /// Since when the table is empty.
    TableEmpty(f64),
    /// Since when the robot presents an object at the handover.
    Presented(f64),
}

/// The person.
#[derive(Debug, Clone)]
pub struct Person {
    pub params: PersonParams,
    state: State,
    /// TCP speed low-passed over [`SPEED_FILTER_S`] (a person judges "still" by eye, not by
    /// one 2 ms cycle of measurement noise), and the time of the last step.
    speed_mps: f64,
    last_t: Option<f64>,
}

/// Time constant of the person's impression of the TCP speed, s.
const SPEED_FILTER_S: f64 = 0.03;

impl Person {
    /// A person following `params`.
    pub fn new(params: PersonParams) -> Person {
        Person {
            params,
            state: State::Idle,
            speed_mps: 0.0,
            last_t: None,
        }
    }

    /// Objects on the table at the start: all, or one.
    pub fn initial_on_table(&self, total: usize) -> usize {
        match self.params.placing {
            Placing::AllAtOnce => total,
            Placing::OneByOne => total.min(1),
        }
    }

    /// The robot presents the object at the handover: near it and still — or near it while
    /// the person already reaches for it (their pull moves the compliant arm a little).
    fn at_handover(&self, v: &PersonView<'_>) -> bool {
        let d = (v.t_base_tool.translation.vector - self.params.t_base_handover.translation.vector)
            .norm();
        let reaching = matches!(self.state, State::Presented(_));
        d <= self.params.handover_radius_m
            && (reaching || self.speed_mps <= self.params.still_speed_mps)
    }

    /// Decides this cycle's action.
    pub fn step(&mut self, v: &PersonView<'_>) -> PersonAction {
        let t = v.robot_time_s;
        let dt = self.last_t.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t = Some(t);
        self.speed_mps = if dt > 0.0 {
            self.speed_mps + (v.tcp_speed_mps - self.speed_mps) * (dt / SPEED_FILTER_S).min(1.0)
        } else if self.speed_mps == 0.0 {
            v.tcp_speed_mps
        } else {
            self.speed_mps
        };
        if v.robot_holds && self.at_handover(v) {
            let since = match self.state {
                State::Presented(s) => s,
                _ => t,
            };
            self.state = State::Presented(since);
            let waited = t - since - self.params.reaction_s;
            if waited < 0.0 {
                return PersonAction::None;
            }
            let f =
                self.params.pull_force_n * (waited / self.params.pull_ramp_s.max(1e-6)).min(1.0);
            // Pull the object out of the gripper: along +tool z (away from the flange).
            let axis = v.t_base_tool.rotation * Vector3::z();
            return PersonAction::Pull {
                force_base_n: axis * f,
            };
        }
        if let State::Presented(_) = self.state {
            self.state = State::Idle;
        }
        if self.params.placing == Placing::OneByOne
            && v.objects_on_table == 0
            && v.objects_pending > 0
            && !v.robot_holds
        {
            let since = match self.state {
                State::TableEmpty(s) => s,
                _ => t,
            };
            self.state = State::TableEmpty(since);
            if t - since >= self.params.reaction_s {
                self.state = State::Idle;
                return PersonAction::PlaceNext;
            }
            return PersonAction::None;
        }
        if let State::TableEmpty(_) = self.state {
            self.state = State::Idle;
        }
        PersonAction::None
    }

    /// "Tray cleared by hand?": the person's answer (the cell removes the tray's objects when
    /// it is yes).
    pub fn tray_cleared_by_hand(&self) -> bool {
        self.params.clears_tray
    }
}

/// Whether the person reaches for the robot as it approaches the handover (a hand in the
/// approach path, `sim.contacts.hand_at_handover`): the TCP is within `reach_m` of the handover
/// position and moves towards it faster than `min_speed_mps`.
pub fn reaches_into_approach(
    tcp_m: &Vector3<f64>,
    tcp_vel_mps: &Vector3<f64>,
    handover_m: &Vector3<f64>,
    reach_m: f64,
    min_speed_mps: f64,
) -> bool {
    let to = handover_m - tcp_m;
    let d = to.norm();
    d <= reach_m && d > 1e-6 && tcp_vel_mps.dot(&(to / d)) > min_speed_mps
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hand_reaches_when_the_robot_comes_towards_the_handover() {
        let h = Vector3::new(0.5, 0.0, 0.2);
        let at = Vector3::new(0.5, -0.2, 0.2);
        assert!(reaches_into_approach(
            &at,
            &Vector3::new(0.0, 0.1, 0.0),
            &h,
            0.3,
            0.05
        ));
        assert!(
            !reaches_into_approach(&at, &Vector3::new(0.0, 0.04, 0.0), &h, 0.3, 0.05),
            "too slow"
        );
        assert!(
            !reaches_into_approach(&at, &Vector3::new(0.1, 0.0, 0.0), &h, 0.3, 0.05),
            "passing by"
        );
        assert!(
            !reaches_into_approach(&at, &Vector3::new(0.0, 0.1, 0.0), &h, 0.1, 0.05),
            "too far"
        );
    }

    fn params() -> PersonParams {
        let mut p = PersonParams::from_config(&rt_config::Config::default());
        p.t_base_handover = Isometry3::translation(0.5, 0.0, 0.4);
        p
    }

    #[test]
    fn pulls_after_the_reaction_time_at_the_handover_only() {
        let mut p = Person::new(params());
        let at = Isometry3::translation(0.51, 0.0, 0.4);
        let away = Isometry3::translation(0.3, 0.2, 0.4);
        fn view(t: f64, pose: &Isometry3<f64>, holds: bool) -> PersonView<'_> {
            PersonView {
                robot_time_s: t,
                t_base_tool: pose,
                tcp_speed_mps: 0.0,
                robot_holds: holds,
                objects_on_table: 0,
                objects_pending: 0,
            }
        }
        assert_eq!(p.step(&view(0.0, &away, true)), PersonAction::None);
        assert_eq!(p.step(&view(0.1, &at, true)), PersonAction::None);
        assert_eq!(p.step(&view(1.0, &at, true)), PersonAction::None);
        let mut last = 0.0;
        for k in 0..20 {
            let t = 1.1 + 0.05 * k as f64;
            match p.step(&view(t, &at, true)) {
                PersonAction::Pull { force_base_n } => last = force_base_n.norm(),
                a => panic!("{a:?} at {t}"),
            }
        }
        assert!((last - 20.0).abs() < 1e-9 && last > 15.0);
        // Not holding anything: no pull.
        assert_eq!(p.step(&view(3.0, &at, false)), PersonAction::None);
    }

    #[test]
    fn single_cycle_speed_noise_and_the_own_pull_do_not_reset_the_handover() {
        let mut p = Person::new(params());
        let at = Isometry3::translation(0.5, 0.0, 0.4);
        let mut pulled_at = None;
        for k in 0..1000 {
            let t = 0.002 * k as f64;
            // Measurement noise: every fifth cycle reads 0.05 m/s (above still_speed_mps);
            // once pulled, the compliant arm moves at 0.03 m/s.
            let v = if pulled_at.is_some() {
                0.03
            } else if k % 5 == 0 {
                0.05
            } else {
                0.0
            };
            let view = PersonView {
                robot_time_s: t,
                t_base_tool: &at,
                tcp_speed_mps: v,
                robot_holds: true,
                objects_on_table: 0,
                objects_pending: 0,
            };
            match p.step(&view) {
                PersonAction::Pull { .. } => {
                    pulled_at.get_or_insert(t);
                }
                a => assert!(pulled_at.is_none(), "{a:?} at {t} after pulling"),
            }
        }
        let t = pulled_at.expect("pulls");
        assert!((1.0..1.1).contains(&t), "pulled at {t}");
    }

    #[test]
    fn places_one_after_another_when_the_table_is_empty() {
        let mut prm = params();
        prm.placing = Placing::OneByOne;
        let mut p = Person::new(prm);
        assert_eq!(p.initial_on_table(3), 1);
        let pose = Isometry3::identity();
        let v = |t: f64, on: usize, pending: usize| PersonView {
            robot_time_s: t,
            t_base_tool: &pose,
            tcp_speed_mps: 0.0,
            robot_holds: false,
            objects_on_table: on,
            objects_pending: pending,
        };
        assert_eq!(p.step(&v(0.0, 1, 2)), PersonAction::None);
        assert_eq!(p.step(&v(1.0, 0, 2)), PersonAction::None);
        assert_eq!(p.step(&v(1.5, 0, 2)), PersonAction::None);
        assert_eq!(p.step(&v(2.0, 0, 2)), PersonAction::PlaceNext);
        assert_eq!(p.step(&v(2.1, 1, 1)), PersonAction::None);
        assert_eq!(p.step(&v(9.0, 0, 0)), PersonAction::None);
    }
}
