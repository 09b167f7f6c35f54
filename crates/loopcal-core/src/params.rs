//! The named parameter layout that every estimator and report speaks in.

/// Physical kind of a parameter (for units and scaling).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Quantity {
    /// A length (m).
    Length,
    /// An angle (rad).
    Angle,
    /// A dimensionless ratio (joint gain, unit-vector component).
    Ratio,
    /// A joint compliance (rad per N m).
    Compliance,
    /// A prismatic joint's compliance (m per N).
    #[serde(rename = "linear_compliance")]
    LinearCompliance,
}

impl Quantity {
    /// SI unit symbol of the quantity in output files: `m`, `rad` or `1`.
    pub fn unit(self) -> &'static str {
        match self {
            Quantity::Length => "m",
            Quantity::Angle => "rad",
            Quantity::Ratio => "1",
            Quantity::Compliance => "rad/(N m)",
            Quantity::LinearCompliance => "m/N",
        }
    }
}

/// One value per quantity (bounds, sigmas, scales).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerQuantity {
    /// For lengths.
    pub length: f64,
    /// For angles.
    pub angle: f64,
    /// For ratios.
    pub ratio: f64,
    /// For compliances.
    pub compliance: f64,
}

impl PerQuantity {
    /// The value for quantity `q`.
    pub fn of(&self, q: Quantity) -> f64 {
        match q {
            Quantity::Length => self.length,
            Quantity::Angle => self.angle,
            Quantity::Ratio => self.ratio,
            Quantity::Compliance | Quantity::LinearCompliance => self.compliance,
        }
    }
}

/// Which part of the loop a parameter belongs to; the order of this enum is the priority
/// with which `auto` identifiability keeps parameters (earlier groups are kept, later ones
/// are fixed when they cannot be separated).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Group {
    /// The instrument's or constraint's own geometry (pivot, plane, line, fixture).
    Block,
    /// Instrument (measurement frame) to robot base.
    Base,
    /// Tool frame or marker point `k` (0-based).
    Tool(usize),
    /// Geometry of joint `i` (0-based).
    Joint(usize),
    /// Non-geometric joint terms (gains).
    Extra,
}

/// One named parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    /// Name as in the exchange format (`a2`, `base.yaw`, `tool.z`, `gain3`).
    pub name: String,
    /// Nominal (starting) value, SI.
    pub nominal: f64,
    /// Physical kind.
    pub quantity: Quantity,
    /// Part of the loop.
    pub group: Group,
    /// For a length that corrects a constant of the model (a URDF joint origin's x, y, z),
    /// that constant: the length the model has is `value + length_offset`. 0 otherwise.
    pub length_offset: f64,
}

/// An ordered set of named parameters.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Layout {
    /// All parameters, in model order.
    pub params: Vec<Parameter>,
}

impl Layout {
    /// Appends a parameter and returns its index.
    pub fn push(&mut self, name: impl Into<String>, nominal: f64, quantity: Quantity, group: Group) -> usize {
        self.params.push(Parameter {
            name: name.into(),
            nominal,
            quantity,
            group,
            length_offset: 0.0,
        });
        self.params.len() - 1
    }
    /// Index of the parameter called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.params.iter().position(|p| p.name == name)
    }
    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.params.len()
    }
    /// Whether the layout is empty.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }
    /// Nominal values in model order.
    pub fn nominal(&self) -> Vec<f64> {
        self.params.iter().map(|p| p.nominal).collect()
    }
    /// Names in model order.
    pub fn names(&self) -> Vec<&str> {
        self.params.iter().map(|p| p.name.as_str()).collect()
    }
}
