//! Loss-of-separation events and the per-flight traffic figures of realistic traffic
//! (docs/model.md, Realistic traffic): accumulated by the simulator every step so that
//! any mode reports them, and ready for the metrics record.

/// One loss of separation: a pair entering LoS, until it separates again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LosEvent {
    /// The pair's flight ids, lower first.
    pub pair: (u32, u32),
    /// The step at which the pair entered LoS.
    pub start_step: u32,
    /// The smallest distance seen during the event, m.
    pub min_d_m: f64,
}

/// The traffic figures of one episode so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrafficStats {
    /// Every LoS event, in order of start.
    pub events: Vec<LosEvent>,
    /// Flight-seconds flown (active flights x dt, summed over steps).
    pub flight_s: f64,
    /// Flights that took part (entered the sector).
    pub flights: u32,
    /// Responding flights that took part (those policy figures count).
    pub responding_flights: u32,
    /// Flight-seconds of responding flights.
    pub responding_flight_s: f64,
    /// Step-waits of entering flights held back by the entry separation.
    pub entry_waits: u32,
    /// Commands that changed a responding flight's track.
    pub turns: u64,
    /// Responding flights that arrived.
    pub arrived: u32,
    /// Flights (any) that exited away from their target.
    pub exited: u32,
    /// Flights (any) that arrived.
    pub arrived_all: u32,
    /// Extra distance flown by arrived responding flights, NM.
    pub extra_nm: f64,
    /// Ids of events still open, into `events`.
    open: Vec<usize>,
    /// Scratch for `update`.
    next_open: Vec<usize>,
}

impl TrafficStats {
    /// Records this step's conflict pairs (pair, distance in m): a pair not in LoS on
    /// the previous step opens an event; an open one tracks its smallest distance.
    pub fn update_los(&mut self, conflicts: &[((u32, u32), f64)], step: u32) {
        self.next_open.clear();
        // Where to look first: past the last open event found. The grid lists the pairs
        // in nearly the same order from one step to the next, so the search from there
        // (then from the start) is a probe or two, where one from the start was half the
        // open events in dense traffic. Each pair is open at most once (a step lists a
        // pair once), so where the search starts cannot change which event it finds.
        let mut from = 0;
        for &(pair, d) in conflicts {
            let (open, events) = (&self.open, &self.events);
            let is = |&e: &usize| events[e].pair == pair;
            let at = (open[from..].iter().position(is).map(|k| from + k))
                .or_else(|| open[..from].iter().position(is));
            match at.map(|k| {
                from = k + 1;
                open[k]
            }) {
                Some(e) => {
                    let ev = &mut self.events[e];
                    ev.min_d_m = ev.min_d_m.min(d);
                    self.next_open.push(e);
                }
                None => {
                    self.next_open.push(self.events.len());
                    self.events.push(LosEvent {
                        pair,
                        start_step: step,
                        min_d_m: d,
                    });
                }
            }
        }
        std::mem::swap(&mut self.open, &mut self.next_open);
    }

    /// LoS events so far.
    pub fn los_events(&self) -> usize {
        self.events.len()
    }

    /// Summed severity of the events, each 1 - (its smallest distance) / d_min.
    pub fn severity_sum(&self, d_min_m: f64) -> f64 {
        self.events.iter().map(|e| 1.0 - e.min_d_m / d_min_m).sum()
    }

    /// Flight-hours flown.
    pub fn flight_hours(&self) -> f64 {
        self.flight_s / 3600.0
    }

    /// Clears everything for a new episode.
    pub fn clear(&mut self) {
        let (mut events, mut open, mut next) = (
            std::mem::take(&mut self.events),
            std::mem::take(&mut self.open),
            std::mem::take(&mut self.next_open),
        );
        events.clear();
        open.clear();
        next.clear();
        *self = Self {
            events,
            open,
            next_open: next,
            ..Self::default()
        };
    }
}

/// The domino effect's numerator: the events under a policy between pairs that had
/// no event under `none` on the same scenario (DEP = this / `none`'s event count).
pub fn new_events(policy: &[LosEvent], none: &[LosEvent]) -> usize {
    policy
        .iter()
        .filter(|e| !none.iter().any(|b| b.pair == e.pair))
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_event_opens_on_entry_and_again_after_separating() {
        let mut t = TrafficStats::default();
        t.update_los(&[((0, 1), 4000.0)], 1);
        t.update_los(&[((0, 1), 3000.0), ((2, 3), 9000.0)], 2);
        t.update_los(&[((0, 1), 3500.0)], 3);
        t.update_los(&[], 4);
        t.update_los(&[((0, 1), 8000.0)], 5);
        assert_eq!(t.los_events(), 3);
        assert_eq!(t.events[0].min_d_m, 3000.0);
        assert_eq!(t.events[1].pair, (2, 3));
        assert_eq!(t.events[2].start_step, 5);
        let sev = t.severity_sum(10_000.0);
        assert!((sev - (0.7 + 0.1 + 0.2)).abs() < 1e-12);
        let none = [t.events[1]];
        assert_eq!(new_events(&t.events, &none), 2);
        t.clear();
        assert_eq!(t.los_events(), 0);
    }
}
