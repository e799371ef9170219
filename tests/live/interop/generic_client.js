// A generic OPC UA client (node-opcua, code no one in pbrlab wrote): browse the virtual reactor, read and write it.
//
// Usage: node generic_client.js ENDPOINT NAMESPACE_URI
// Prints one line "RESULT <JSON>": the browse names under Objects/Reactor (two levels), the reactor namespace's index, the
// biomass reading (value, status, source time), and the status of each write.

"use strict";
const { OPCUAClient, MessageSecurityMode, SecurityPolicy, AttributeIds, DataType, makeBrowsePath } = require("node-opcua");

async function main() {
    const [endpoint, uri] = process.argv.slice(2);
    const client = OPCUAClient.create({
        securityMode: MessageSecurityMode.None, securityPolicy: SecurityPolicy.None, endpointMustExist: false,
        connectionStrategy: { maxRetry: 0 },
    });
    await client.connect(endpoint);
    const session = await client.createSession();
    const out = {};
    try {
        const nsArray = (await session.read({ nodeId: "i=2255", attributeId: AttributeIds.Value })).value.value;
        const ns = nsArray.indexOf(uri);
        out.ns = ns;
        const objects = await session.browse("i=85");
        const reactor = objects.references.find((r) => r.browseName.name === "Reactor");
        out.names = [];
        const level1 = await session.browse(reactor.nodeId.toString());
        for (const ref of level1.references) {
            out.names.push(ref.browseName.name);
            const level2 = await session.browse(ref.nodeId.toString());
            for (const sub of level2.references) out.names.push(`${ref.browseName.name}/${sub.browseName.name}`);
        }
        const resolve = async (path) => {
            const res = await session.translateBrowsePath(makeBrowsePath("i=85", path.map((p) => `/${ns}:${p}`).join("")));
            return res.targets[0].targetId.toString();
        };
        const biomass = await session.read({ nodeId: await resolve(["Reactor", "Biomass", "SensorValue"]),
            attributeId: AttributeIds.Value });
        out.biomass = { value: biomass.value.value, status: biomass.statusCode.value,
            source: biomass.sourceTimestamp ? biomass.sourceTimestamp.toISOString() : null };
        const target = await resolve(["Reactor", "DilutionRate", "TargetValue"]);
        const mode = await resolve(["Reactor", "Mode"]);
        const write = async (nodeId, dataType, value) => (await session.write({
            nodeId, attributeId: AttributeIds.Value, value: { value: { dataType, value } } })).value;
        out.write_ok = await write(target, DataType.Double, 0.2);
        out.write_range = await write(target, DataType.Double, 7.5);
        out.write_type = await write(target, DataType.Int32, 1);
        out.write_mode = await write(mode, DataType.String, "manual");
        const back = await session.read({ nodeId: target, attributeId: AttributeIds.Value });
        out.target_after = back.value.value;
    } finally {
        await session.close();
        await client.disconnect();
    }
    console.log(`RESULT ${JSON.stringify(out)}`);
}

main().catch((err) => { console.error(`generic_client: ${err && err.message}`); process.exit(1); });
