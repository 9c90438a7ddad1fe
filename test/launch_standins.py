"""Stand-ins for the Jazzy ``launch`` 3.4.3 / ``launch_ros`` 0.26.6 classes the launch file
uses (neither is installable in the venv), written from their sources at those releases:
they accept and refuse what the real constructors accept and refuse (the type checks of
``launch.utilities.normalize_to_list_of_substitutions`` and ``ensure_argument_type``,
``launch_ros.utilities.normalize_parameters``), and evaluate like the real ``perform`` /
``evaluate`` (``os.path.join``, ``eval`` with ``math``, the condition's 'true'/'false'/'1'/'0',
a parameter file given as a list of substitutions is their concatenation).

:func:`install` puts them into ``sys.modules`` as ``launch``, ``launch.actions``, ...;
:func:`evaluate` resolves a LaunchDescription with given launch arguments into what
``ros2 launch`` would start: per node its executable and ``--ros-args`` parameter files
(dicts written to a YAML file as launch_ros does).
"""
import collections.abc
import math
import os
import pathlib
import sys
import types

import yaml


# --- launch ---------------------------------------------------------------------------------

class Substitution:
    def perform(self, context):  # pragma: no cover - every stand-in overrides it
        raise NotImplementedError


SomeSubstitutionsType_types_tuple = (str, Substitution, collections.abc.Iterable)


class SubstitutionFailure(RuntimeError):
    pass


def ensure_argument_type(argument, types_, argument_name, caller=None):
    """launch.utilities.ensure_argument_type: TypeError unless isinstance(argument, types_)."""
    if not isinstance(types_, tuple):
        types_ = (types_,)
    if not isinstance(argument, types_):
        raise TypeError(f"{caller + ': ' if caller else ''}Expected '{argument_name}' to be one "
                        f"of {types_}, but got '{type(argument)}'")


class TextSubstitution(Substitution):
    def __init__(self, *, text):
        ensure_argument_type(text, str, 'text', 'TextSubstitution')
        self.text = text

    def perform(self, context):
        return self.text


def normalize_to_list_of_substitutions(subs):
    """launch 3.4.3: a str, a Substitution, or an iterable of str / Substitution - nothing
    else (a nested list is a TypeError)."""
    def normalize(x):
        if isinstance(x, Substitution):
            return x
        if isinstance(x, str):
            return TextSubstitution(text=x)
        raise TypeError(f"Failed to normalize given item of type '{type(x)}', when only 'str' "
                        f"or 'launch.Substitution' were expected.")
    if isinstance(subs, str):
        return [TextSubstitution(text=subs)]
    if isinstance(subs, Substitution):
        return [subs]
    return [normalize(y) for y in subs]


def perform_substitutions(context, subs):
    return ''.join(s.perform(context) for s in subs)


class LaunchConfiguration(Substitution):
    def __init__(self, variable_name, *, default=None):
        self.variable_name = normalize_to_list_of_substitutions(variable_name)
        self.default = None if default is None else normalize_to_list_of_substitutions(default)

    def perform(self, context):
        name = perform_substitutions(context, self.variable_name)
        if name in context.launch_configurations:
            return context.launch_configurations[name]
        if self.default is not None:
            return perform_substitutions(context, self.default)
        raise SubstitutionFailure(f"launch configuration '{name}' does not exist")


class PathJoinSubstitution(Substitution):
    def __init__(self, substitutions):
        self.substitutions = normalize_to_list_of_substitutions(substitutions)

    def perform(self, context):
        return os.path.join(*[s.perform(context) for s in self.substitutions])


class PythonExpression(Substitution):
    def __init__(self, expression, *, python_modules=('math',)):
        self.expression = normalize_to_list_of_substitutions(expression)
        self.python_modules = normalize_to_list_of_substitutions(list(python_modules))

    def perform(self, context):
        expression = perform_substitutions(context, self.expression)
        return str(eval(expression, {'math': math}))  # noqa: S307 - the launch file's own text


class IfCondition:
    def __init__(self, predicate_expression):
        self.predicate = normalize_to_list_of_substitutions(predicate_expression)

    def evaluate(self, context):
        value = perform_substitutions(context, self.predicate).lower()
        if value in ('true', '1'):
            return True
        if value in ('false', '0'):
            return False
        raise ValueError(f"invalid condition expression {value!r} (launch: "
                         f"InvalidConditionExpressionError)")


class UnlessCondition(IfCondition):
    """launch.conditions.UnlessCondition: the same predicate rule, negated."""

    def evaluate(self, context):
        return not super().evaluate(context)


class DeclareLaunchArgument:
    def __init__(self, name, *, default_value=None, description=None, choices=None, **kwargs):
        ensure_argument_type(name, str, 'name', 'DeclareLaunchArgument')
        self.name = name
        self.default_value = (None if default_value is None
                              else normalize_to_list_of_substitutions(default_value))
        if choices is not None:
            if not choices or not all(isinstance(c, str) for c in choices):
                raise ValueError('choices must be a non-empty list of str')
        self.choices = choices
        self.description = description
        if kwargs:
            raise TypeError(f'unexpected arguments {sorted(kwargs)}')


class LaunchDescription:
    def __init__(self, initial_entities=None):
        self.entities = list(initial_entities or [])


# --- launch_ros -----------------------------------------------------------------------------

class FindPackageShare(Substitution):
    share = None  # the test sets the directory standing in for share/hydro_ftc

    def __init__(self, package):
        self.package = normalize_to_list_of_substitutions(package)

    def perform(self, context):
        assert perform_substitutions(context, self.package) == 'hydro_ftc'
        return str(FindPackageShare.share)


class ParameterValue:
    """launch_ros.parameter_descriptions.ParameterValue (normalize_typed_substitution)."""

    def __init__(self, value, *, value_type=None):
        if value_type not in (None, str, bool, int, float):
            raise TypeError(f'value_type {value_type!r} not supported')
        if isinstance(value, (Substitution, str)) or (
                isinstance(value, collections.abc.Iterable)
                and not isinstance(value, (bytes, dict))):
            self.value = normalize_to_list_of_substitutions(value)
        elif value_type is not None and not isinstance(value, value_type):
            raise TypeError(f'value {value!r} is not a {value_type.__name__}')
        else:
            self.value = value
        self.value_type = value_type

    def evaluate(self, context):
        if not isinstance(self.value, list):
            return self.value
        text = perform_substitutions(context, self.value)
        if self.value_type is str:
            return text
        loaded = yaml.safe_load(text)
        if self.value_type is not None and not isinstance(loaded, self.value_type):
            raise TypeError(f'{text!r} does not evaluate to a {self.value_type.__name__}')
        return loaded


def normalize_parameter_dict(parameters):
    if not isinstance(parameters, collections.abc.Mapping):
        raise TypeError('expected dict')
    out = {}
    for name, value in parameters.items():
        key = tuple(normalize_to_list_of_substitutions(name))
        if isinstance(value, collections.abc.Mapping):
            raise TypeError('the launch file uses flat dotted names')
        if isinstance(value, ParameterValue):
            out[key] = value
        elif isinstance(value, str):
            out[key] = tuple(normalize_to_list_of_substitutions(yaml.dump(value)))
        elif isinstance(value, Substitution):
            out[key] = tuple(normalize_to_list_of_substitutions(value))
        elif isinstance(value, (float, bool, int, bytes)):
            out[key] = value
        else:
            raise TypeError(f'Unexpected type for parameter value {value!r}')
    return out


def normalize_parameters(parameters):
    """launch_ros.utilities.normalize_parameters: a list of parameter files (str, Path,
    Substitution or an iterable of str / Substitution, concatenated) and dicts."""
    if isinstance(parameters, str) or not isinstance(parameters, collections.abc.Sequence):
        raise TypeError(f'Expecting list of parameters, got {parameters}')
    out = []
    for param in parameters:
        if isinstance(param, collections.abc.Mapping):
            out.append(normalize_parameter_dict(param))
        else:
            if isinstance(param, pathlib.Path):
                param = str(param)
            ensure_argument_type(param, SomeSubstitutionsType_types_tuple, 'parameters')
            out.append(tuple(normalize_to_list_of_substitutions(param)))
    return out


class Node:
    def __init__(self, *, executable, package=None, name=None, namespace=None, exec_name=None,
                 parameters=None, remappings=None, ros_arguments=None, arguments=None,
                 output='log', condition=None, **kwargs):
        self.executable = normalize_to_list_of_substitutions(executable)
        self.package = None if package is None else normalize_to_list_of_substitutions(package)
        self.name = None if name is None else normalize_to_list_of_substitutions(name)
        if parameters is not None:
            ensure_argument_type(parameters, list, 'parameters', 'Node')
            parameters = normalize_parameters(parameters)
        self.parameters = parameters or []
        # launch.descriptions.Executable: each argument a str, a Substitution or an iterable
        # of them (normalize_to_list_of_substitutions; a nested list or a number is refused)
        self.arguments = ([] if arguments is None
                          else [normalize_to_list_of_substitutions(a) for a in arguments])
        ensure_argument_type(output, str, 'output', 'Node')
        self.condition = condition
        if kwargs:
            raise TypeError(f'unexpected arguments {sorted(kwargs)}')


# --- installing and evaluating -----------------------------------------------------------------

MODULES = {
    'launch': {'LaunchDescription': LaunchDescription, 'Substitution': Substitution},
    'launch.actions': {'DeclareLaunchArgument': DeclareLaunchArgument},
    'launch.conditions': {'IfCondition': IfCondition, 'UnlessCondition': UnlessCondition},
    'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration,
                             'PathJoinSubstitution': PathJoinSubstitution,
                             'PythonExpression': PythonExpression,
                             'TextSubstitution': TextSubstitution},
    'launch_ros': {},
    'launch_ros.actions': {'Node': Node},
    'launch_ros.parameter_descriptions': {'ParameterValue': ParameterValue},
    'launch_ros.substitutions': {'FindPackageShare': FindPackageShare},
}


def install(monkeypatch, share):
    """Put the stand-ins into sys.modules (undone by ``monkeypatch``); ``share`` stands in
    for the installed share/hydro_ftc."""
    FindPackageShare.share = share
    for name, attrs in MODULES.items():
        module = types.ModuleType(name)
        for key, value in attrs.items():
            setattr(module, key, value)
        monkeypatch.setitem(sys.modules, name, module)


class Context:
    def __init__(self, configurations):
        self.launch_configurations = dict(configurations)


def evaluate(description, arguments, params_dir):
    """{executable: [arguments..., --ros-args ...]} of the nodes ``ros2 launch`` would start.

    Launch arguments not given take their defaults; a value outside ``choices`` is refused
    as ros2 launch refuses it. Dict parameters are written to ``params_dir`` as YAML under
    ``/**: ros__parameters`` (what launch_ros does), after the parameter files, in order.
    """
    config = {}
    declared = {}
    for entity in description.entities:
        if isinstance(entity, DeclareLaunchArgument):
            declared[entity.name] = entity
    unknown = set(arguments) - set(declared)
    if unknown:
        raise ValueError(f'undeclared launch arguments {sorted(unknown)}')
    context = Context({})
    for name, arg in declared.items():
        if name in arguments:
            value = arguments[name]
        elif arg.default_value is not None:
            value = perform_substitutions(context, arg.default_value)
        else:
            raise ValueError(f'launch argument {name!r} needs a value')
        if arg.choices is not None and value not in arg.choices:
            raise ValueError(f'argument {name}:={value} is not one of {arg.choices}')
        config[name] = value
    context = Context(config)
    started = {}
    for i, entity in enumerate(description.entities):
        if not isinstance(entity, Node):
            continue
        if entity.condition is not None and not entity.condition.evaluate(context):
            continue
        executable = perform_substitutions(context, entity.executable)
        args = [perform_substitutions(context, a) for a in entity.arguments] + ['--ros-args']
        if entity.name is not None:
            args += ['-r', f'__node:={perform_substitutions(context, entity.name)}']
        for j, param in enumerate(entity.parameters):
            if isinstance(param, dict):
                flat = {}
                for key, value in param.items():
                    name = perform_substitutions(context, key)
                    if isinstance(value, ParameterValue):
                        flat[name] = value.evaluate(context)
                    elif isinstance(value, tuple):
                        flat[name] = yaml.safe_load(perform_substitutions(context, value))
                    else:
                        flat[name] = value
                path = pathlib.Path(params_dir) / f'launch_params_{i}_{j}.yaml'
                path.write_text(yaml.safe_dump({'/**': {'ros__parameters': flat}}))
            else:
                path = perform_substitutions(context, param)
            args += ['--params-file', str(path)]
        started[executable] = args
    return started
