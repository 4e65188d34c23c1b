//! `calibrate --report FILE.html`: the page of one analysis, from the same JSON document
//! `calibrate --json` prints (`output::html`), the ros2_control YAML of its parameters and
//! the `--plot` figures that fit a page. No I/O: the caller writes the file.

use super::{internal, Calibrated, Result};
use crate::calibrate::report::{parameters, ros2_control_yaml};
use crate::calibrate::{scene, session};
use crate::output::{html, plots};

impl Calibrated {
    /// The self-contained HTML page of analysis `i`; the YAML block names the controller
    /// `controller` (with `ros1_keys`, the ROS 1 keys too), as `--ros2-control` writes it.
    pub fn html_report(&self, i: usize, controller: &str, ros1_keys: bool) -> Result<String> {
        let a = &self.analyses[i];
        let doc = self.json_of(i)?;
        let g = self.options.config.robot.geometry();
        // The parameters `calibrate --json` and `--ros2-control` give: the same choice.
        let extra = a.loaded.as_ref().map_or(&[][..], |l| &l.warnings[..]);
        let params = parameters(&a.calibration, extra, self.options.method, &g);
        let yaml = params
            .controller
            .as_ref()
            .map(|p| ros2_control_yaml(p, controller, ros1_keys));
        let scene = match &a.loaded {
            Some(l) => {
                let belief = session::options(&self.options.config).belief;
                scene::for_report(&a.calibration, &l.signals, &belief, &l.names.join(", "))
            }
            None => scene::tuples_only(&a.calibration, &a.names.join(", ")),
        };
        let figures = plots::figures(&scene, html::wants_figure).map_err(internal)?;
        Ok(html::calibration_page(&html::PageInput {
            doc: &doc,
            yaml: yaml.as_deref(),
            figures: &figures,
        }))
    }
}
