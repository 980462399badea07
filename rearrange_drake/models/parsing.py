"""A Drake Parser that finds the package's models: the one the station and the arms' control
plants (motion.arm_model) both parse with."""

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from rearrange_drake.models import PACKAGE_XML


def new_parser(plant: MultibodyPlant) -> Parser:
    """A Parser for `plant` that resolves package://rearrange_drake/..."""
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PACKAGE_XML))
    return parser


def read_package_file(parser: Parser, url: str) -> str:
    """The text of a package://... file, through the parser's package map."""
    package, _, rel = url.removeprefix("package://").partition("/")
    with open(f"{parser.package_map().GetPath(package)}/{rel}") as f:
        return f.read()
