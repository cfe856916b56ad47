//! Assembling `ros2msg` schema texts: a type's own `.msg` text followed by the text of
//! every type it depends on, each after a separator line and `MSG: pkg/Type`, the form
//! MCAP's `ros2msg` schema encoding and rosbag2 store.

/// The separator rosbag2 writes between definitions: exactly 80 `=`.
pub const SEPARATOR: &str =
    "================================================================================";

/// One message definition: its short name (`std_msgs/Header`), its `.msg` text and the
/// definitions it uses directly.
pub struct Definition {
    pub name: &'static str,
    pub text: &'static str,
    pub uses: fn() -> Vec<Definition>,
}

impl Definition {
    /// The full schema text: own text, then each dependency once, depth first.
    pub fn schema(&self) -> String {
        let mut seen: Vec<&'static str> = vec![self.name];
        let mut out = String::from(self.text.trim_end());
        out.push('\n');
        append_dependencies(self, &mut seen, &mut out);
        out
    }
}

fn append_dependencies(def: &Definition, seen: &mut Vec<&'static str>, out: &mut String) {
    for dep in (def.uses)() {
        if seen.contains(&dep.name) {
            continue;
        }
        seen.push(dep.name);
        out.push_str(SEPARATOR);
        out.push('\n');
        out.push_str("MSG: ");
        out.push_str(dep.name);
        out.push('\n');
        out.push_str(dep.text.trim_end());
        out.push('\n');
        append_dependencies(&dep, seen, out);
    }
}

/// Implements [`crate::RosMessage`] for a type from its package, name, `.msg` text and
/// the message types its fields use directly.
macro_rules! ros_message {
    ($ty:ty, $pkg:literal, $name:literal, $text:expr, [$($dep:ty),* $(,)?]) => {
        impl $crate::ros_message::RosMessage for $ty {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
            fn definition() -> String {
                <$ty as $crate::schema::HasDefinition>::def().schema()
            }
        }
        impl $crate::schema::HasDefinition for $ty {
            fn def() -> $crate::schema::Definition {
                $crate::schema::Definition {
                    name: concat!($pkg, "/", $name),
                    text: $text,
                    uses: || vec![$(<$dep as $crate::schema::HasDefinition>::def()),*],
                }
            }
        }
    };
}
pub(crate) use ros_message;

/// A message type's own definition, used to assemble schemas of the types that embed it.
pub trait HasDefinition {
    fn def() -> Definition;
}
